"""Build step for the one compiled part: the fused CPU cost-volume kernels (``ramvsnet/models/_fused_cost.c``).

Everything else lives in pyproject.toml. The extension is optional: where no C compiler is available the install
still succeeds and inference uses the pure-torch path (``ramvsnet.models.fused_cost.available()`` says which).
"""

import platform

from setuptools import Extension, setup

flags = ["-O3", "-fno-math-errno", "-std=c11"]
if platform.machine() in ("x86_64", "AMD64"):
    flags.append("-DRAMVSNET_TARGET_CLONES=1")

setup(
    ext_modules=[
        Extension("ramvsnet.models._fused_cost", ["ramvsnet/models/_fused_cost.c"], extra_compile_args=flags,
                  optional=True),
    ]
)
