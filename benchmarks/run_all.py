"""Run every ``bench_*.py`` in this folder, each in its own process."""

import subprocess
import sys
from pathlib import Path

failed = [
    b.name
    for b in sorted(Path(__file__).parent.glob("bench_*.py"))
    if subprocess.run([sys.executable, str(b)], check=False).returncode != 0
]
if failed:
    sys.exit(f"benchmarks failed: {', '.join(failed)}")
