# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_bringup: the network runner (`lpv run`), emulation, the launch file."""

from glob import glob

from setuptools import find_packages, setup

package_name = "lpv_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="LPV tracking maintainers",
    maintainer_email="maintainers@lpv-tracking.invalid",
    description="Bring-up of the live LPV tracking network",
    license="Apache-2.0",
    # executables: plain scripts that listen for signals first (lpv_core.stop_request);
    # `record` is the recorder's former name (ros2 run lpv_bringup record): lpv_recorder's node
    scripts=["scripts/run", "scripts/record", "scripts/lifecycle_manager"],
    entry_points={
        # verbs of the `lpv` command (lpv_core.cli.VERB_GROUP): name = module:register
        "lpv.verbs": [
            "run = lpv_bringup.verbs:register_run",
        ],
    },
)
