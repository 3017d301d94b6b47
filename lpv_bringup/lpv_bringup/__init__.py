# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_bringup: scenarios, parameters, the network runner (`lpv run`) and launch files."""
