"""`make bench`: every benchmark of this folder in turn, then the issue's targets, one line each.

  python benchmarks/run_all.py [--only NAME ...]

Each script runs in its own process (its output streams through as it runs) and prints its
targets as ``target NAME measured X required Y ok|short``; this driver repeats those lines at the
end, with the test suite's wall time from the last `make test` on this machine (pytest's JUnit
report, ``runs/test-report.xml``; "not measured" before one ran). A script that fails is named
and the driver exits 1 after the others have run.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["bench_sampling.py", "bench_maze.py", "bench_novelty.py", "bench_skills.py", "bench_skill_fit.py",
           "bench_rl.py", "bench_image_agents.py"]
SUITE_REPORT = HERE.parent / "runs" / "test-report.xml"
SUITE_TARGET_S = 600.0  # issue 53: the suite within 10 minutes on a clean clone of a 2-core machine


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def suite_line() -> str:
    if not SUITE_REPORT.exists():
        return f"target suite measured - required {SUITE_TARGET_S:.0f} short (not measured here: run `make test` first)"
    suite = ET.parse(SUITE_REPORT).getroot()
    suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
    seconds, tests = float(suite.get("time", "nan")), int(suite.get("tests", "0"))
    ok = "ok" if seconds <= SUITE_TARGET_S else "short"
    return (f"target suite measured {seconds:.0f} required {SUITE_TARGET_S:.0f} {ok} "
            f"(seconds, {tests} tests, the last `make test`: {SUITE_REPORT.name})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", choices=SCRIPTS, help="run these scripts only")
    args = ap.parse_args()
    print(f"CPU: {cpu_name()}")
    targets, failed = [], []
    for script in args.only or SCRIPTS:
        print(f"== {script}", flush=True)
        proc = subprocess.Popen([sys.executable, str(HERE / script)], stdout=subprocess.PIPE, text=True)
        for line in proc.stdout:
            sys.stdout.write(line)
            if line.startswith("target "):
                targets.append(line.rstrip("\n"))
        if proc.wait() != 0:
            failed.append(script)
    print("== targets")
    for line in targets + [suite_line()]:
        print(line)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
