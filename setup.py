"""Build step for the three compiled parts: the fused CPU cost-volume kernels (``ramvsnet/models/_fused_cost.c``), the
heads' 3×3×3 conv (``ramvsnet/models/_head_conv.c``) and fusion's consistency check
(``ramvsnet/pointcloud/_consistency.c``).

Everything else lives in pyproject.toml. All extensions are optional: where no C compiler is available the install
still succeeds, and inference and fusion use their pure-torch paths (``ramvsnet.models.fused_cost.available()`` and
``ramvsnet.pointcloud.native_fusion.available()`` say which).
"""

import platform

from setuptools import Extension, setup

#: The vector types and multi-versioning both model kernels include.
VECTORS = "ramvsnet/models/_vectors.h"
flags = ["-O3", "-fno-math-errno", "-std=c11"]
if platform.machine() in ("x86_64", "AMD64"):
    flags.append("-DRAMVSNET_TARGET_CLONES=1")

setup(
    ext_modules=[
        Extension("ramvsnet.models._fused_cost", ["ramvsnet/models/_fused_cost.c"], depends=[VECTORS],
                  extra_compile_args=flags, optional=True),
        # fused multiply-adds: ISO C mode (-std=c11) would otherwise keep every multiply and add apart
        Extension("ramvsnet.models._head_conv", ["ramvsnet/models/_head_conv.c"], depends=[VECTORS],
                  extra_compile_args=[*flags, "-ffp-contract=fast"], optional=True),
        Extension("ramvsnet.pointcloud._consistency", ["ramvsnet/pointcloud/_consistency.c"],
                  extra_compile_args=["-O3", "-std=c11"], optional=True),
    ]
)
