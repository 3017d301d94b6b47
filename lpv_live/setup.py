# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Setup script of the lpv_live package (ament_python)."""

from setuptools import find_packages, setup

package_name = "lpv_live"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/live_view.yaml"]),  # --params-file
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    # executables: plain scripts that listen for signals first (lpv_core.stop_request)
    scripts=["scripts/live_view"],
    maintainer="LPV tracking maintainers",
    maintainer_email="maintainers@lpv-tracking.invalid",
    description="Live view of a run in Foxglove (WebSocket)",
    license="Apache-2.0",
)
