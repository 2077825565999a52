"""The web page of a sweep report's folder, remade from its CSVs (``pareto.csv``,
``groups.csv``) without the database; for reports shipped without one::

    .venv/bin/python scripts/sweep_page.py sweeps/risk-weight
"""

from __future__ import annotations

import argparse
from pathlib import Path

from testbed.figures.pages import write_sweep_page


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a report folder (testbed report --out)")
    parser.add_argument("--sweep", help="the sweep's name (default: the folder's)")
    args = parser.parse_args()
    print(write_sweep_page(args.folder, args.sweep or args.folder.name))


if __name__ == "__main__":
    main()
