#!/usr/bin/env python3
"""Thin entry point: ``geopid.lab.fault_proxy`` (run ``udp_fault_proxy.py --help``)."""

import sys

from geopid.lab.fault_proxy import main

if __name__ == "__main__":
    sys.exit(main())
