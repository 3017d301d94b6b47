# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Setup script of the plant_sim package (ament_python)."""

from setuptools import find_packages, setup

package_name = "plant_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/plant_sim.yaml"]),  # --params-file
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    # executables: plain scripts that listen for signals first (lpv_core.stop_request)
    scripts=["scripts/plant_sim"],
    maintainer="LPV tracking maintainers",
    maintainer_email="maintainers@lpv-tracking.invalid",
    description="Plant node: coupled LPV agents, rho, states and sim clock",
    license="Apache-2.0",
)
