# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_recorder: the bag recorder node (`ros2 run lpv_recorder record`, `lpv record`)."""

from setuptools import find_packages, setup

package_name = "lpv_recorder"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/record.yaml"]),  # --params-file
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="LPV tracking maintainers",
    maintainer_email="maintainers@lpv-tracking.invalid",
    description="The bag recorder node of the LPV tracking network",
    license="Apache-2.0",
    # the executable: a plain script that listens for signals first (lpv_core.stop_request)
    scripts=["scripts/record"],
    entry_points={
        # verbs of the `lpv` command (lpv_core.cli.VERB_GROUP): name = module:register
        "lpv.verbs": [
            "record = lpv_recorder.verbs:register_record",
        ],
    },
)
