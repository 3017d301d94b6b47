# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""plant_sim: the coupled plant of the network, stepped in lockstep or in real time."""
