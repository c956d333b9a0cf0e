"""A tiny stage runner: each stage is timed, and a failure is recorded, not raised.

A stage that fails (bad input, a missing marker, an internal error) is reported with its name and
message; stages that need its outputs are skipped with the reason, and the rest still run, so the
report always shows what succeeded.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from heteronav.errors import HeteronavError
from heteronav.progress import ProgressHook


class StepSkipped(HeteronavError):
    """A step that cannot run on these inputs (no depth source, no robot link); not a failure."""


@dataclass(frozen=True)
class Stage:
    """A named step with the names of the stages whose outputs it needs."""

    name: str
    run: Callable[[], None]
    needs: tuple[str, ...] = ()
    label: str = ""


@dataclass
class StageRecord:
    """How a stage went: ``status`` is ``ok``, ``failed`` or ``skipped`` (a step that cannot run on
    these inputs, or one that needs a step that did not succeed)."""

    name: str
    status: str
    seconds: float
    message: str = ""
    detail: str = field(default="", repr=False)
    started_unix: float | None = None  # wall clock [s since the epoch] when the stage began (None: skipped)

    def to_dict(self) -> dict:
        return {"name": self.name, "status": self.status, "seconds": round(self.seconds, 4), "message": self.message,
                "started_unix": None if self.started_unix is None else round(self.started_unix, 3)}


def _release_freed_memory() -> None:
    from heteronav.mapping.terrain_stream import release_freed_memory

    release_freed_memory()


def run_stages(stages: Sequence[Stage], progress: ProgressHook | None = None) -> list[StageRecord]:
    """Run stages in order; return one record per stage."""
    records: list[StageRecord] = []
    status: dict[str, str] = {}
    total = len(stages)
    for k, st in enumerate(stages):
        if progress:
            progress(k, total, "mission")
        missing = [n for n in st.needs if status.get(n) != "ok"]
        if missing:
            rec = StageRecord(st.name, "skipped", 0.0, f"needs {', '.join(missing)}, which did not succeed")
        else:
            t0, started = time.perf_counter(), time.time()
            try:
                st.run()
                rec = StageRecord(st.name, "ok", time.perf_counter() - t0)
            except StepSkipped as exc:
                rec = StageRecord(st.name, "skipped", time.perf_counter() - t0, str(exc))
            except HeteronavError as exc:
                rec = StageRecord(st.name, "failed", time.perf_counter() - t0, str(exc))
            except Exception as exc:  # a bug must not lose the report of what succeeded
                rec = StageRecord(st.name, "failed", time.perf_counter() - t0,
                                  f"internal error: {type(exc).__name__}: {exc}", traceback.format_exc())
        if not missing:
            rec.started_unix = started
            _release_freed_memory()  # a step's freed temporaries are not carried through the next ones
        status[st.name] = rec.status
        records.append(rec)
    if progress:
        progress(total, total, "mission")
    return records
