#!/usr/bin/env python3
"""Thin entry point: ``geopid.lab.soak`` (run ``soak.py --help``)."""

import sys

from geopid.lab.soak import main

if __name__ == "__main__":
    sys.exit(main())
