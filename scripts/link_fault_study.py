#!/usr/bin/env python3
"""Thin entry point: ``geopid.lab.link_faults`` (run ``link_fault_study.py --help``)."""

import sys

from geopid.lab.link_faults import main

if __name__ == "__main__":
    sys.exit(main())
