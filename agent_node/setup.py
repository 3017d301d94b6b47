# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Setup script of the agent_node package (ament_python)."""

from setuptools import find_packages, setup

package_name = "agent_node"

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
    description="Follower agent node: the consensus protocol u_i = -K_i(rho) {...}",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "agent_node = agent_node.agent_node:main",
            "agent_group = agent_node.agent_group:main",
        ],
    },
)
