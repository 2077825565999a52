"""Regenerate the shipped worlds, ``worlds/data/{warehouse,corridor}.yaml``.

Each file is its generator's default world (fixed default seed), so
``load_world(...) == generate(name)``; ``tests/test_generators.py`` checks that they
are in sync. Run after changing a generator::

    .venv/bin/python scripts/make_worlds.py
"""

from __future__ import annotations

from pathlib import Path

import worlds
from worlds.generators import generate

DATA_DIR = Path(worlds.__file__).parent / "data"
SHIPPED = ("warehouse", "corridor")


def main() -> None:
    for name in SHIPPED:
        path = generate(name).save(DATA_DIR / f"{name}.yaml")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
