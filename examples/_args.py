"""Shared command-line options of the examples."""

from __future__ import annotations

import argparse


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint of the workstation")
    p.add_argument("--station", default=None, help="station id to command as (when authority is held)")
    return p
