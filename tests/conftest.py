"""Test configuration: a ``device`` fixture running each test on cpu and, where present, cuda:0."""

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.init()

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def _generated_code_lines(kernel) -> tuple[list[str], list[str]]:
    """Lines of the generated C++ of a CPU kernel (whole file, and its forward function), comments removed."""
    import glob
    import os

    import warp as wp

    module = kernel.module
    module.load(wp.get_device("cpu"))
    folder = f"wp_{module.name}_{module.get_module_hash().hex()[:7]}"
    (path,) = glob.glob(os.path.join(wp.config.kernel_cache_dir, folder, "*.cpp"))
    src = open(path).read()
    body = src[src.index("_cpu_kernel_forward(") :]

    def code(text):
        return [ln for ln in text.splitlines() if not ln.strip().startswith("//")]

    return code(src), code(body)


@pytest.fixture
def generated_code():
    """The function (kernel) -> (lines of the generated C++ file, lines of its CPU forward function)."""
    return _generated_code_lines
