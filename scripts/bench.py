#!/usr/bin/env python3
"""Thin entry point: ``geopid.lab.bench.cli`` (run ``bench.py --help``)."""

import sys

from geopid.lab.bench.cli import main

if __name__ == "__main__":
    sys.exit(main())
