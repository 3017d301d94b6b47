# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_core: pure-Python numerical core (ament_python package, also pip-installable)."""

from glob import glob

from Cython.Build import cythonize
from setuptools import Extension, find_packages, setup

package_name = "lpv_core"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["scenarios/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/scenarios", glob("lpv_core/scenarios/*.yaml")),
    ],
    install_requires=["setuptools", "numpy", "scipy", "cvxpy", "clarabel", "PyYAML",
                      "matplotlib"],
    zip_safe=False,
    maintainer="LPV tracking maintainers",
    maintainer_email="maintainers@lpv-tracking.invalid",
    description="Gain-scheduled leader-follower tracking for interconnected LPV systems: core",
    license="Apache-2.0",
    # the executable: a plain script that listens for signals first (lpv_core.stop_request)
    scripts=["scripts/lpv"],
    ext_modules=cythonize([Extension("lpv_core._kernels", ["lpv_core/_kernels.pyx"],
                                     extra_compile_args=["-O2", "-ffp-contract=off"])],
                          language_level=3,
                          # colcon reads this script's stdout as its package's metadata:
                          # Cython's "Compiling ... because it changed" there fails the
                          # build of a fresh tree or after an edit of the .pyx
                          quiet=True),
)
