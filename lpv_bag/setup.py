# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_bag: run bags without ROS (MCAP and rosbag2 writer, reader, repair, types)."""

from setuptools import find_packages, setup

package_name = "lpv_bag"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="LPV tracking maintainers",
    maintainer_email="maintainers@lpv-tracking.invalid",
    description="Run bags of the LPV tracking network without ROS",
    license="Apache-2.0",
    entry_points={
        # verbs of the `lpv` command (lpv_core.cli.VERB_GROUP): name = module:register
        "lpv.verbs": [
            "repair = lpv_bag.verbs:register_repair",
        ],
    },
)
