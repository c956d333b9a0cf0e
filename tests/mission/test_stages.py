from heteronav.errors import InputError
from heteronav.mission.stages import Stage, run_stages


def test_a_failed_stage_is_recorded_and_only_its_dependants_are_skipped():
    ran = []

    def ok(name):
        return lambda: ran.append(name)

    def bad():
        raise InputError("marker: no marker id 7 found in the image")

    def bug():
        raise ZeroDivisionError("division by zero")

    seen = []
    records = run_stages([
        Stage("a", ok("a")), Stage("b", bad, ("a",)), Stage("c", ok("c"), ("b",)), Stage("d", ok("d"), ("a",)),
        Stage("e", bug), Stage("f", ok("f"), ("e",)),
    ], progress=lambda done, total, label: seen.append((done, total)))
    status = {r.name: r.status for r in records}
    assert status == {"a": "ok", "b": "failed", "c": "skipped", "d": "ok", "e": "failed", "f": "skipped"}
    assert ran == ["a", "d"]
    b = next(r for r in records if r.name == "b")
    assert b.message == "marker: no marker id 7 found in the image"
    e = next(r for r in records if r.name == "e")
    assert e.message.startswith("internal error: ZeroDivisionError") and "Traceback" in e.detail
    assert "needs b" in next(r for r in records if r.name == "c").message
    assert seen[0] == (0, 6) and seen[-1] == (6, 6)
