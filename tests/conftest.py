"""Suite-wide set-up. pymavlink's mavutil picks its MAVLink version from MAVLINK20 when it is
first imported; set it before any test module imports pymavlink so every test sees MAVLink 2."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
