"""What runs once per sample or per message at close or offline costs O(n) in the run length.

A recorder's close was once quadratic (``LossLedger.missing_by_stamps`` evaluated ``max`` of
a set for every element of it: 8 s for the 25 s demo run, the runner killed the recorder). These
tests time the same work at n and at 10 n samples in the same test and assert on the RATIO of the
two times, never on a time: linear work gives ~10 (less where a fixed cost shows), quadratic
~100; the bound is 30. Each time is the best of 3 (CPU time of this thread, so a process that
takes the other core does not count); the sizes keep each test well under 2 s on a 2-core VM.
With t(n) = L + Q (linear and quadratic parts at n), t(10 n) / t(n) >= 30 once Q >= 0.29 L: a
quadratic part is caught once it costs about a third of the rest at the small size (the old
ledger close: 16 ms against 6 ms of feeding at 1000 samples). The stamp evidence is also
checked against a plain set implementation of its rule.
"""
from __future__ import annotations

import random
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tsmc_ros import topics
from tsmc_ros.io.loss import (CONTROLLER_STATE_TOPICS, DRIVER_SAMPLE_TOPICS, SAMPLE_TOPICS,
                              LossLedger)

MS = 1_000_000
RATIO_MAX = 30.0
REPEAT = 3


def _cpu(f: Callable[[], object]) -> float:
    t = time.thread_time()
    f()
    return time.thread_time() - t


def _ratio(small: Callable[[], object], large: Callable[[], object]) -> float:
    """best-of-3 time of ``large`` over best-of-3 time of ``small``; ``large`` is repeated only
    while the ratio is above the bound but within 3x of it (a linear cost passes on its first
    try, a quadratic one fails on it)."""
    small()                                          # warm-up: imports, caches
    t_small = min(_cpu(small) for _ in range(REPEAT))
    t_large = float('inf')
    for _ in range(REPEAT):
        t_large = min(t_large, _cpu(large))
        if not RATIO_MAX <= t_large / t_small < 3 * RATIO_MAX:
            break                                    # clearly linear, or clearly not
    return t_large / max(t_small, 1e-9)


# ------------------------------------------------------------------ the loss ledger

def _feed(n: int, drop_every: int = 0) -> LossLedger:
    """A ledger that took n samples of every 1 kHz topic (sequence numbers and stamps) as the
    recorder feeds it, and the nodes' end-of-run announcements; every ``drop_every``-th sample
    of /tsmc_controller/network missing."""
    led = LossLedger(MS)
    for t in SAMPLE_TOPICS:
        s = led.message(t, 1)
        assert s is not None
        s.publisher = topics.DRIVER_NODE if t in DRIVER_SAMPLE_TOPICS else topics.CONTROLLER_NODE
        led.stamp(t, 0)
        message, stamp = led.message, led.stamp
        drop = drop_every if t == topics.NETWORK else 0
        for k in range(1, n):
            if drop and k % drop == 0:
                continue
            message(t, k + 1)
            stamp(t, k * MS)
    led.announce(topics.DRIVER_NODE, {t: n for t in DRIVER_SAMPLE_TOPICS})
    led.announce(topics.CONTROLLER_NODE, {t: n for t in SAMPLE_TOPICS
                                          if t not in DRIVER_SAMPLE_TOPICS})
    return led


def _close(n: int) -> dict[str, dict[str, object]]:
    return _feed(n, drop_every=100).report(list(topics.PACKAGE_TOPICS))


def test_loss_ledger_feed_and_report_cost_is_linear_in_the_samples() -> None:
    n = 1000
    r = _close(n)
    # what it found is right at both sizes: 1 in 100 network samples missing, the rest whole
    assert r[topics.NETWORK]['missing_by_stamps'] == (n - 1) // 100
    assert _close(10 * n)[topics.NETWORK]['lost'] == (10 * n - 1) // 100
    assert all(r[t]['lost'] == 0 for t in SAMPLE_TOPICS if t != topics.NETWORK)
    # the close alone (the report of ledgers already fed: no feeding cost to hide behind) ...
    small, large = _feed(n, 100), _feed(10 * n, 100)
    names = list(topics.PACKAGE_TOPICS)
    ratio = _ratio(lambda: small.report(names), lambda: large.report(names))
    assert ratio < RATIO_MAX, f'ledger report: {ratio:.0f}x the time for 10x the samples'
    # ... and all the ledger does over a recording, feed and close
    ratio = _ratio(lambda: _close(n), lambda: _close(10 * n))
    assert ratio < RATIO_MAX, f'ledger feed + report: {ratio:.0f}x the time for 10x the samples'


def _missing_by_sets(led: LossLedger) -> dict[str, int]:
    """The stamp rule of tsmc_ros.io.loss written plainly with sets (the reference)."""
    st = led._stamps
    out = {t: 0 for t in SAMPLE_TOPICS}
    if any(s.off for s in st.values()):
        return out
    for r in range(max(len(s.runs) for s in st.values())):
        got = {t: ({i for i, v in enumerate(s.runs[r]) if v} if r < len(s.runs) else set())
               for t, s in st.items()}
        answers = set().union(*(got[t] for t in (topics.CURRENT_CMD, *CONTROLLER_STATE_TOPICS)))
        proven: dict[str, set[int]] = {topics.JOINT_STATES: got[topics.JOINT_STATES] | answers}
        js = proven[topics.JOINT_STATES]
        if js:
            top = max(js)
            for t in (topics.CLOCK, topics.GROUND_TRUTH):
                proven[t] = {k for k in js if k < top}
        proven[topics.CURRENT_CMD] = got[topics.CURRENT_CMD].union(
            *(got[t] for t in CONTROLLER_STATE_TOPICS))
        if got[topics.CURRENT_CMD]:
            top = max(got[topics.CURRENT_CMD])
            for t in CONTROLLER_STATE_TOPICS:
                proven[t] = {k for k in got[topics.CURRENT_CMD] if k < top}
        for t, p in proven.items():
            if got[t]:
                lo = min(got[t])
                out[t] += sum(1 for k in p - got[t] if k > lo)
    return out


def test_stamp_evidence_equals_the_plain_set_rule_on_random_recordings() -> None:
    rng = random.Random(7)
    for case in range(60):
        led = LossLedger(MS)
        for _ in range(rng.randint(1, 3)):                 # runs: stamps restart
            start, length = rng.randint(0, 40), rng.randint(0, 300)
            keep = {t: rng.choice((1.0, 0.99, 0.9, 0.5, 0.0)) for t in SAMPLE_TOPICS}
            cut = {t: rng.randint(start, start + length) if rng.random() < 0.3
                   else start + length for t in SAMPLE_TOPICS}
            ks = list(range(start, start + length))
            for t in SAMPLE_TOPICS:
                if rng.random() < 0.2:
                    continue                                # a topic absent from this run
                sel = [k for k in ks if k < cut[t] and rng.random() < keep[t]]
                for k in sel or [start]:
                    led.stamp(t, k * MS)
        assert led.missing_by_stamps() == _missing_by_sets(led), case


# ------------------------------------------------------------------ tsmc metrics on a bag

def _bag(path: Path, n: int) -> Path:
    """A bag of n samples at 1 kHz of the topics ``tsmc metrics`` reads (tracking, reference,
    joint states, command), as the nodes encode them."""
    from tsmc_ros.io.bag import BagWriter, QosProfile, WriterOptions
    from tsmc_ros.io.cdr import JointStateEncoder

    names = topics.JOINT_NAMES
    full = JointStateEncoder(names, (3, 3, 3)).encode
    js = JointStateEncoder(names, (3, 0, 3)).encode
    cmd = JointStateEncoder(names, (0, 0, 3)).encode
    x = np.sin(np.outer(np.arange(n) * 1e-3, [1.0, 2.0, 3.0])).tolist()
    with BagWriter(path, WriterOptions(overwrite=True)) as w:
        for t in (topics.TRACKING, topics.REFERENCE, topics.JOINT_STATES, topics.CURRENT_CMD):
            w.add_topic(t, topics.PACKAGE_TOPICS[t], [QosProfile(depth=topics.DEPTH_1KHZ)])
        write = w.write
        for k in range(n):
            s, v = k * MS, x[k]
            write(topics.TRACKING, full(s, v, v, v), s)
            write(topics.REFERENCE, full(s, v, v, v), s)
            write(topics.JOINT_STATES, js(s, v, (), v), s)
            write(topics.CURRENT_CMD, cmd(s, (), (), v), s)
        w.set_custom({'controller_type': 'tsmc'})
    return path


def test_metrics_of_a_bag_cost_is_linear_in_the_samples(tmp_path: Path) -> None:
    from tsmc_ros.tools.metrics_cli import load_run

    n = 3000
    small, large = _bag(tmp_path / 'small', n), _bag(tmp_path / 'large', 10 * n)
    run = load_run(large)
    assert len(run.series.t_e) == 10 * n and run.series.t_q is not None
    assert len(run.series.t_q) == 10 * n
    ratio = _ratio(lambda: load_run(small), lambda: load_run(large))
    assert ratio < RATIO_MAX, f'tsmc metrics: {ratio:.0f}x the time for 10x the samples'


# ------------------------------------------------------------------ the animation

def test_animation_frames_do_not_grow_with_the_run() -> None:
    from tsmc_ros.tools.animation import AnimationOptions, frame_indices, frame_rate

    opt = AnimationOptions()
    counts = {}
    for seconds in (1.0, 8 * np.pi, 250.0, 2500.0):
        t = np.arange(int(round(seconds * 1000)) + 1) * 1e-3
        idx = frame_indices(t, frame_rate(float(t[-1]), opt))
        assert idx[0] == 0 and idx[-1] == len(t) - 1 and (np.diff(idx) > 0).all()
        counts[seconds] = len(idx)
    # a short run keeps 8 frames per second of sim time (t = 0, 1/8, ..., the last sample) ...
    assert counts[1.0] == 9 and counts[8 * np.pi] == 203
    # ... a long one becomes a time-lapse of at most max_frames frames, spread over the run
    assert opt.max_frames - 5 <= counts[250.0] <= opt.max_frames
    assert opt.max_frames - 5 <= counts[2500.0] <= opt.max_frames
