"""The regression checks (:mod:`testbed.studies.regression`) as JUnit XML, the test report
CI servers show: a test case per scenario and localiser, a failure per regression."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from testbed.studies.regression import Check


def write_junit(checks: list[Check], path: str | Path) -> Path:
    """The checks as JUnit XML: a test case per scenario and localiser, a failure per
    regression (CI servers show it as a test report)."""
    failures = sum(not c.passed for c in checks)
    wall = sum(r.wall_s for c in checks for r in c.runs)
    suite = ET.Element(
        "testsuite",
        name="testbed-regress",
        tests=str(len(checks)),
        failures=str(failures),
        errors="0",
        time=f"{wall:.3f}",
    )
    for c in checks:
        case = ET.SubElement(
            suite,
            "testcase",
            classname=f"regress.{c.localiser}",
            name=c.scenario.name,
            time=f"{sum(r.wall_s for r in c.runs):.3f}",
        )
        if not c.passed:
            ET.SubElement(case, "failure", message="; ".join(c.regressions)).text = _details(c)
        ET.SubElement(case, "system-out").text = _details(c)
    root = ET.Element("testsuites", tests=str(len(checks)), failures=str(failures))
    root.append(suite)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(out, encoding="utf-8", xml_declaration=True)
    return out


def _details(check: Check) -> str:
    """A check's numbers, one line per metric, for the JUnit report."""
    lines = []
    for m, st in check.measured.stats.items():
        low, high = check.intervals[m]
        bound = "-" if check.limits is None else f"{check.limits[m]:.3f}"
        lines.append(
            f"{m}: median {st['median']:.3f} (95% bootstrap {low:.3f}..{high:.3f}), "
            f"p90 {st['p90']:.3f}, bound on the median {bound}"
        )
    lines.append(f"failure rate {check.measured.failure_rate:.2f} over {len(check.runs)} seeds")
    return "\n".join(lines)
