#!/usr/bin/env python
"""Run ``nasrem bench`` (the project's side-by-side measurements) from a checkout.

    .venv/bin/python scripts/bench.py [CONFIG] [--quick] [--repeats N] [--summary PATH] [--also CONFIG]

The same as ``nasrem bench``; see :mod:`nasrem.bench` for what each figure is. ``docs/benchmarks.md``
records a full run with the machine it ran on.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nasrem.bench import main

if __name__ == "__main__":
    sys.exit(main())
