# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_analysis: recorded runs analysed offline (replay, ``lpv analyze``), no ROS."""

from setuptools import find_packages, setup

package_name = "lpv_analysis"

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
    description="Offline analysis of recorded LPV tracking runs",
    license="Apache-2.0",
    entry_points={
        # verbs of the `lpv` command (lpv_core.cli.VERB_GROUP): name = module:register
        "lpv.verbs": [
            "analyze = lpv_analysis.verbs:register_analyze",
        ],
    },
)
