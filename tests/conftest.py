"""The test suite's runs check behaviour, not this host's speed: real-time runs start without the
start-up budget (nasrem.run.preflight), whose own tests clear this."""

from __future__ import annotations

import os

os.environ["NASREM_STARTUP_BUDGET"] = "off"
