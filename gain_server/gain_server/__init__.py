# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""gain_server: the node that publishes the gain schedule of a scenario, latched."""
