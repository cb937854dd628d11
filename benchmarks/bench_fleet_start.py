"""A fleet mission in a fresh process (as `bloomtrack mission` runs one): with and without loading, before the
vehicles' processes fork, what each of them would otherwise import on its own (fleet._load_before_fork).

Each run is a new Python process flying one 2-hour mission of three vehicles 10 km apart along the 17 April
2021 front (the benchmark fleet of fleet_acceptance.py); the two kinds alternate, so a busy spell of the
shared machine falls on both.  Prints each run's wall time of the mission, the means and their ratio.

Run:  python benchmarks/bench_fleet_start.py [--runs 4] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from common import DEFAULT_DATA

ONE_RUN = """
import sys, time
from pathlib import Path
from tempfile import TemporaryDirectory
sys.path.insert(0, {bench!r})
from common import OLCI_KERNEL, ROOT
from fleet_acceptance import starts_along_front
from bloomtrack.mission import fleet, load_config, load_world
if {naive!r}:
    fleet._load_before_fork = lambda: None  # each vehicle's process imports for itself, as before
paper = ROOT / "configs" / "paper_mission.toml"
world = load_world(load_config(paper), Path({data!r}))
starts = starts_along_front(world, load_config(paper), 3, 10000.0)
cfg = load_config(paper, ["fleet.vehicles=3", f"fleet.starts={{starts}}", "fleet.spacing_m=3000.0",
                          "limits.max_time_s=7200", "run.seed=0"])
with TemporaryDirectory() as tmp:
    t0 = time.perf_counter()
    fleet.run_fleet(cfg, Path(tmp), data_dir=Path({data!r}), kernel=OLCI_KERNEL, world=world, report=False)
    print(time.perf_counter() - t0)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="fresh processes of each kind")
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    bench = str(Path(__file__).resolve().parent)
    times: dict[str, list[float]] = {"each vehicle imports": [], "loaded before the fork": []}
    for k in range(args.runs):
        for name in times:
            code = ONE_RUN.format(bench=bench, naive=name == "each vehicle imports", data=str(args.data_dir))
            out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=600)
            times[name].append(float(out.stdout.strip().splitlines()[-1]))
            print(f"run {k + 1}: {name}: {times[name][-1]:.2f} s", flush=True)
    naive, loaded = (sum(v) / len(v) for v in times.values())
    print(f"2-hour three-vehicle mission in a fresh process: {naive:.2f} s when each vehicle imports, {loaded:.2f} s")
    print(f"loaded before the fork: {naive / loaded:.2f}x faster ({naive - loaded:.2f} s less)")


if __name__ == "__main__":
    main()
