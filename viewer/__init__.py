"""Headless rendering of morphs (moderngl on EGL). Not yet implemented: see the README."""
