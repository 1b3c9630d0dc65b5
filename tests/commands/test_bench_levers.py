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


def test_code_levers_put_back_code_of_the_same_labels():
    """Each of the bench's code baselines (the code before a lever of issue 21) labels a
    generated take exactly as today's code does, per frame and through tracklets: the rows
    beside today's differ in time only."""
    import numpy as np
    from romo_blender.body.layouts import load_layout
    from romo_blender.dev.benchmarks.label_baselines import CODE_LEVERS
    from romo_blender.labelling.networks import label_capture
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    raw = generate_take("production", n_frames=120, seed=5, noise="production").capture

    def labels():
        return [label_capture(raw, layout, per_frame=pf).labels for pf in (True, False)]
    want = labels()
    for name, patch in CODE_LEVERS.items():
        with patch():
            got = labels()
        assert all(np.array_equal(g, w) for g, w in zip(got, want)), name


def test_option_rows_run_their_options():
    from romo_blender.dev.benchmarks.pipeline import OPTIONS, versus_today
    seen, report = [], {}
    versus_today(report, "x", 10, 1, O.DEFAULT, lambda align_key_hz=0.0: seen.append(align_key_hz),
                 options={"keyed": OPTIONS["keyed_alignment"]})
    assert sorted(seen) == [0.0, 0.0, 40.0] and "x_keyed_fps" in report


def test_keyed_alignment_option_aligns_fewer_frames_and_changes_little():
    """The option the bench's keyed_alignment rows time: the heading of frames between keys
    is slerped (so it differs from the network's own), the labels nearly all the same."""
    import numpy as np
    from romo_blender.body.layouts import load_layout
    from romo_blender.dev.benchmarks.pipeline import OPTIONS
    from romo_blender.labelling.networks import label_capture
    from romo_blender.synth.takes import generate_take
    layout = load_layout("production")
    raw = generate_take("production", n_frames=120, seed=5, noise="production").capture
    every = label_capture(raw, layout, per_frame=True)
    keyed = label_capture(raw, layout, per_frame=True, **OPTIONS["keyed_alignment"])
    # the keys are the network's (but where the flip guard or the temporal check turned one)
    same = np.abs(keyed.heading - every.heading).max((1, 2)) < 1e-5
    assert same[::3].mean() > 0.9 and same.mean() < 0.9
    assert not np.array_equal(keyed.heading, every.heading)
    assert np.mean(keyed.labels == every.labels) > 0.99
