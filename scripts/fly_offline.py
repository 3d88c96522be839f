#!/usr/bin/env python3
"""Thin entry point: ``geopid.lab.fly_offline`` (run ``fly_offline.py --help``)."""

import sys

from geopid.lab.fly_offline import main

if __name__ == "__main__":
    sys.exit(main())
