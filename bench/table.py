"""Score table layout: size on disk, cold build, first move and a busy solver's memory, beside another checkout's.

Prints one JSON object.  For this checkout and ``--baseline`` (another checkout's ``services/``), alternating
round after round, each step in a fresh process of its own and each checkout with its own empty cache folder:

- build: ``table.build`` of the English board from an empty cache (the kernels loaded from numba's cache
  first, on a small board, untimed): wall and CPU seconds, peak RSS in MB, the seconds of it the store
  spent writing the levels' codes and masks (``store_s``), and the entry's size on disk;
- walks: the table opened and warmed as the solver service has it (``Table.warm``), then ``--walks`` requests'
  first moves from the start (``games.table_steps``: the whole walk, as ``bench/solver.py``'s warm core times
  it), p50/p99 in ms; the process's PSS and RSS (``/proc/self/smaps_rollup``) and the PSS and RSS of the
  table's own mappings (``/proc/self/smaps``) in MB, after warming and after the walks: what a solver that
  has served that many games keeps mapped.

The machine is shared: ``load_avg`` (1-minute) is read before and after each step.

    python bench/table.py [--walks 2000] [--rounds 2] [--baseline /work/wt-base/services]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

WARM_KERNELS = """
import tempfile
from pathlib import Path
from pegtwin.boards import parse_board
from pegtwin.solver import table
from pegtwin.solver.bitboard import geometry_of
small = geometry_of(parse_board({"name": "warm", "rows": 3, "cols": 5, "layout": ["ooooo"] * 3, "start_empty": [0],
    "directions": [[-1, 0], [1, 0], [0, -1], [0, 1]], "symmetry": "dihedral8", "geometry": {"spacing": 0.5,
    "top_y": 0, "thickness": 0.1, "hole_radius": 0.1, "peg_radius": 0.05, "peg_height": 0.2}}))
table.build(small, Path(tempfile.mkdtemp()), show_progress=False).warm()
"""

CHILD_BUILD = WARM_KERNELS + """
import json, resource, sys, time
from pegtwin.solver.bitboard import load_geometry
spent = {"put_keys": 0.0, "put_masks": 0.0}  # seconds the store takes to write the layout, out of the build's
for name in spent:
    def timed(*a, _f=getattr(table.FileStore, name), _n=name):
        t = time.perf_counter()
        r = _f(*a)
        spent[_n] += time.perf_counter() - t
        return r
    setattr(table.FileStore, name, timed)
t, c = time.perf_counter(), time.process_time()
tb = table.build(load_geometry(), Path(sys.argv[1]), show_progress=False)
wall, cpu = time.perf_counter() - t, time.process_time() - c
files = {f.name: f.stat().st_size for f in tb.folder.iterdir()}
print(json.dumps({"wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
                  "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                  "store_s": {k: round(v, 3) for k, v in spent.items()},
                  "on_disk_mb": round(sum(files.values()) / 1e6, 1), "files": files}))
"""

CHILD_WALKS = """
import json, sys, time
from pathlib import Path
from pegtwin.solver import table
from pegtwin.solver.bitboard import load_geometry
from pegtwin.solver.games import seeded_rng, table_steps

def memory(folder):
    out = {"pss_mb": 0.0, "rss_mb": 0.0, "table_pss_mb": 0.0, "table_rss_mb": 0.0}
    with open("/proc/self/smaps_rollup") as f:
        for line in f:
            name, _, rest = line.partition(":")
            if name in ("Pss", "Rss"):
                out[name.lower() + "_mb"] = int(rest.split()[0]) / 1024
    ours = False
    with open("/proc/self/smaps") as f:
        for line in f:
            head = line.split()
            if head and "-" in head[0] and not head[0].endswith(":"):
                ours = len(head) >= 6 and head[5].startswith(str(folder))
            elif ours and head and head[0] in ("Pss:", "Rss:"):
                out["table_" + head[0][:-1].lower() + "_mb"] += int(head[1]) / 1024
    return {k: round(v, 1) for k, v in out.items()}

def pct(xs, q):
    s = sorted(xs)
    return round(s[min(len(s) - 1, int(q * len(s)))] * 1e3, 3)

geom = load_geometry()
tb = table.load(geom, Path(sys.argv[1]), show_progress=False).warm()
warm = memory(tb.folder)
scores, times = tb.scores, []
for i in range(int(sys.argv[2])):
    t = time.perf_counter()
    next(table_steps(tb, geom.start, scores[i % len(scores)], seeded_rng(i)))
    times.append(time.perf_counter() - t)
print(json.dumps({"walks": len(times), "first_move_p50_ms": pct(times, 0.5), "first_move_p99_ms": pct(times, 0.99),
                  "after_warm": warm, "after_walks": memory(tb.folder)}))
"""


def _child(code: str, services: Path, *args: str) -> dict[str, Any]:
    load = os.getloadavg()[0]
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(services)})
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return {**result, "load_avg": [round(load, 2), round(os.getloadavg()[0], 2)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--walks", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--baseline", default="/work/wt-base/services",
                    help="another checkout's services/ to set beside this one (default /work/wt-base/services)")
    args = ap.parse_args()
    checkouts = {"this": ROOT / "services", "baseline": Path(args.baseline)}
    out: dict[str, Any] = {"cpus": len(os.sched_getaffinity(0)), "checkouts": {k: str(v) for k, v in checkouts.items()}}
    runs: dict[str, list[dict[str, Any]]] = {label: [] for label in checkouts}
    with tempfile.TemporaryDirectory(prefix="bench-table-") as tmp:
        for r in range(args.rounds):
            for label, services in checkouts.items():
                cache = Path(tmp) / f"{label}-{r}"
                build = _child(CHILD_BUILD, services, str(cache))
                walks = _child(CHILD_WALKS, services, str(cache), str(args.walks))
                runs[label].append({"build": build, "walks": walks})
                subprocess.run(["rm", "-rf", str(cache)], check=True)
    out.update(runs)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
