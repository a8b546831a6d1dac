"""PEP 668 helpers for deploy/setup.sh (standard library only: it runs before anything is installed).

    python3 deploy/pep668.py managed [--stdlib DIR]   exit 0 when pip may not install into this Python
    python3 deploy/pep668.py pth SITE_PACKAGES         print a .pth line that puts SITE_PACKAGES first

A Python is externally managed when its stdlib directory holds an ``EXTERNALLY-MANAGED`` file and it is not a
virtual environment (PEP 668: the marker is ignored inside a venv).  On such a machine setup.sh installs into
``.venv`` and writes the ``pth`` line into the user's site directory, so that the system ``python3`` (the README's
``python3 -m pytest -q``) imports the venv's packages first; the line does nothing inside any virtual environment.
"""

from __future__ import annotations

import argparse
import sys
import sysconfig
from pathlib import Path

MARKER = "EXTERNALLY-MANAGED"


def externally_managed(stdlib: Path | None = None, in_venv: bool | None = None) -> bool:
    """True when pip refuses to install into this interpreter (PEP 668)."""
    directory = stdlib if stdlib is not None else Path(sysconfig.get_path("stdlib"))
    venv = in_venv if in_venv is not None else sys.prefix != sys.base_prefix
    return not venv and (directory / MARKER).is_file()


def pth_line(site_packages: str) -> str:
    """One ``.pth`` line: add ``site_packages`` (and its own .pth files) first on sys.path, outside any venv."""
    if "'" in site_packages or "\n" in site_packages:
        raise ValueError(f"unsupported path {site_packages!r}")
    # site.addsitedir also runs the venv's own .pth files (pip's editable install is one); it appends, so the
    # entries it added are then moved in front of the system's dist-packages.
    return (f"import sys, site; p = '{site_packages}'; n = len(sys.path); "
            "sys.prefix == sys.base_prefix and p not in sys.path and "
            "(site.addsitedir(p) or sys.path.__setitem__(slice(None), sys.path[n:] + sys.path[:n]))\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pep668")
    sub = parser.add_subparsers(dest="cmd", required=True)
    managed = sub.add_parser("managed")
    managed.add_argument("--stdlib", type=Path, default=None)
    pth = sub.add_parser("pth")
    pth.add_argument("site_packages")
    args = parser.parse_args(argv)
    if args.cmd == "managed":
        return 0 if externally_managed(args.stdlib) else 1
    sys.stdout.write(pth_line(args.site_packages))
    return 0


if __name__ == "__main__":
    sys.exit(main())
