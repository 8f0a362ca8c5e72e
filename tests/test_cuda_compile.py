"""The CUDA path compiles: every kernel module built to PTX for a Hopper GPU (H100/H200)
with Warp's own NVRTC, which needs no GPU, so machines without one still check the code
that ``device="cuda"`` runs."""

import importlib
import inspect

import pytest
import warp as wp

from morph.device import resolve

MODULES = ["kernels.flow", "kernels.interpolate", "kernels.intersect", "kernels.lattice", "kernels.proximity", "kernels.raycast",
           "kernels.wide", "kernels.wide_build"]
#: Compute capability of the H100 and H200.
HOPPER = 90


def _nvrtc_archs():
    """The GPU architectures this Warp build's NVRTC compiles for (none where it has none)."""
    resolve()  # initialises Warp
    for name in ("warp._src.context", "warp.context"):  # the runtime's home across Warp versions
        try:
            runtime = importlib.import_module(name).runtime
        except (ImportError, AttributeError):
            continue
        return tuple(getattr(runtime, "nvrtc_supported_archs", None) or ())
    return ()


@pytest.mark.parametrize("name", MODULES)
def test_every_kernel_compiles_for_cuda(name, tmp_path):
    if not hasattr(wp, "compile_aot_module") or HOPPER not in _nvrtc_archs():
        pytest.skip("this Warp build cannot compile CUDA code for sm_90 ahead of time (no NVRTC)")
    module = importlib.import_module(name)
    kernels = [k for _, k in inspect.getmembers(module) if isinstance(k, wp.Kernel)]
    assert kernels
    (ptx,) = wp.compile_aot_module(module, arch=HOPPER, module_dir=tmp_path, use_ptx=True)
    text = ptx.read_bytes().decode("ascii", errors="replace")
    for kernel in kernels:
        assert f".entry {kernel.key}_" in text, f"{kernel.key} has no CUDA entry point"
