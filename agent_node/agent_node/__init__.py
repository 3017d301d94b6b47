# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""agent_node: follower i of the network, computing u_i from its neighbours' states."""
