# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_live: the live view of a run in Foxglove (WebSocket), the node ``live_view``."""
