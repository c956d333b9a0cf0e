"""Rerun recording benchmark: size and extra time of ``mission --rerun`` on the default mission.

Runs the default mission (scene ``lab``) once, then records it with
:func:`heteronav.viz.rerun_log.record_mission`: the first call in the process (it imports
rerun-sdk and starts its encoder) and three warm repeats, each timed; the recording's size on
disk and the entities it holds (read back with ``rerun.dataframe.load_recording``). Targets
(issue 17): under 50 MB and under 2 s of extra time. The mission's own time is reported beside it.

Usage: python benchmarks/rerun_bench.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from _common import machine, write_results

TARGET_MB = 50.0
TARGET_EXTRA_S = 2.0


def main() -> int:
    info = machine()
    from heteronav.mission.run import run_mission

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        res = run_mission("lab", tmp / "mission")
        mission_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        from heteronav.viz.rerun_log import record_mission

        first = record_mission(res.outputs, tmp / "mission" / "survey", tmp / "first.rrd")
        first_s = time.perf_counter() - t0
        warm = []
        for i in range(3):
            t0 = time.perf_counter()
            record_mission(res.outputs, tmp / "mission" / "survey", tmp / f"warm{i}.rrd")
            warm.append(time.perf_counter() - t0)
        import rerun
        import rerun.dataframe as dataframe

        entities = sorted({c.entity_path for c in dataframe.load_recording(tmp / "first.rrd").schema().component_columns()})
        size_mb = first["bytes"] / 1e6
    data = {"machine": info, "rerun_sdk": rerun.__version__, "scene": "lab", "mission_s": mission_s,
            "record_first_call_s": first_s, "record_warm_s": warm, "record_warm_best_s": min(warm),
            "size_mb": size_mb, "entities": entities, "targets": {"size_mb": TARGET_MB, "extra_s": TARGET_EXTRA_S}}
    ok = size_mb < TARGET_MB and first_s < TARGET_EXTRA_S
    md = ["# Rerun recording of the default mission\n",
          f"Scene `lab`, default mission; rerun-sdk {rerun.__version__}. Measured on a loaded shared machine "
          f"({info['cpus']} CPUs, load {info['load_avg_1m_at_start']} at start): rerun on a quiet one for final "
          "figures.\n",
          "| what | value | target |", "|---|---|---|",
          f"| mission without recording (s) | {mission_s:.1f} | - |",
          f"| recording, first call in the process (s) | {first_s:.2f} | < {TARGET_EXTRA_S:g} |",
          f"| recording, warm (best of 3, s) | {min(warm):.2f} | - |",
          f"| recording size (MB) | {size_mb:.2f} | < {TARGET_MB:g} |",
          f"| entities | {len(entities)} | - |", "",
          f"Targets met: {ok}.", ""]
    write_results("rerun", data, "\n".join(md) + "\n")
    print("\n".join(md))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
