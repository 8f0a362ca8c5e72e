"""Smoke test of benchmarks/bench_render.py at its smallest size: it runs, prints its table and
writes its records, and both renderers draw the same silhouette. Nothing asserts on time
beyond it being positive."""

import importlib.util
import json
import os
import pathlib
import subprocess
import sys

import pytest

import viewer

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_bench_render_quick(tmp_path):
    ok, reason = viewer.context_available("egl")
    if not ok:
        pytest.skip(f"no EGL context: {reason}")
    out = tmp_path / "records.json"
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_render.py"), "--quick", "--repeat", "1", "--frames", "2",
         "--json", str(out)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, env={**os.environ, "PYTHONPATH": path},
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("machine: ") and "| ---: |" in proc.stdout
    data = json.loads(out.read_text(encoding="utf-8"))
    assert {"cpu", "cores", "gl_renderer", "pyrender"} <= set(data["machine"])
    records = data["records"]
    assert [(r["size"], r["samples"]) for r in records] == [("1920x1080", 1), ("1920x1080", 4)]
    for record in records:
        assert record["triangles"] == 100000
        assert record["viewer_s"] > 0.0 and record["viewer_fps"] > 0.0
        if importlib.util.find_spec("pyrender") is not None:
            assert record["pyrender_s"] > 0.0 and record["ratio"] > 0.0
            assert record["overlap"] > 0.95  # the same in-between seen by the same camera
        else:
            assert record["pyrender_s"] is None and "pyrender columns left out" in proc.stdout
