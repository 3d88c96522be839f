#!/usr/bin/env python3
"""Thin entry point: ``geopid.lab.study.cli`` (run ``paper_study.py --help``)."""

import sys

from geopid.lab.study.cli import main

if __name__ == "__main__":
    sys.exit(main())
