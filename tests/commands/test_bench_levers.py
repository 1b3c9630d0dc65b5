"""The bench's lever rows: jobs alternate, each keeps its best time, and a job runs under
its own network configuration."""

from romo_blender import onnx_sessions as O
from romo_blender.dev.benchmarks.pipeline import LEVERS, best_times, under


def test_best_times_alternates_and_keeps_every_job():
    order = []
    jobs = {k: (lambda k=k: order.append(k)) for k in "abc"}
    best = best_times(jobs, 3)
    assert order == list("abc") + list("cba") + list("abc")
    assert set(best) == set("abc") and all(0 <= s < 1 for s in best.values())


def test_under_runs_with_its_config_and_restores(monkeypatch):
    monkeypatch.delenv("ROMO_THREADS", raising=False)
    seen = []
    cfg = LEVERS["onnx_1thread_64"]
    under(cfg, lambda: seen.append(O.current()))()
    assert seen == [cfg] and O.current() == O.DEFAULT


def test_today_is_the_code_before_issue_21():
    assert O.TODAY == O.RunConfig(threads=0, spinning=True, batch=0, workers=1)
    assert O.TODAY not in LEVERS.values()


def test_versus_today_rows():
    from romo_blender.dev.benchmarks.pipeline import versus_today
    seen, report = [], {}
    cfg = O.RunConfig(threads=1, batch=8)
    versus_today(report, "x", 100, 1, cfg, lambda k: seen.append((k, O.current())), 7, levers={"one": LEVERS["onnx_1thread"]})
    assert set(report) == {"x_fps", "x_today_fps", "x_speedup", "x_one_fps"}
    assert {c for _, c in seen} == {cfg, O.TODAY, LEVERS["onnx_1thread"]} and all(k == 7 for k, _ in seen)
