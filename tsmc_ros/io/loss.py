"""Loss accounting of a recording, per topic and per publisher (pure: no rclpy).

Three independent witnesses of what a publisher sent, each blind where another sees:

* **Sequence numbers.** A DDS writer numbers its samples 1, 2, 3, ... and the middleware hands a
  raw subscription each message's ``publication_sequence_number``. Per publisher stream a jump
  is a *hole*; a stream that starts above 1 from a publisher that appeared after the recorder was
  ready lost its *head* (a publisher already running when recording began has an unrecorded
  past, reported as ``before_start``, not as loss; so has every node's /diagnostics, which
  starts with the node). A sequence number at or below the last one
  is a new writer (a restarted node): a new stream.
* **End-of-run announcements.** The package's publishers put ``published <topic>`` = messages
  written so far in their /diagnostics status (1 Hz, and once more with ``final`` True after the
  run). Announced minus the last sequence number received is the stream's missing *tail*, which
  sequence numbers alone cannot see.
* **Sample stamps** (the package's 1 kHz topics only). The controller answers only samples it
  received, so an answer stamped t_k proves /joint_states t_k was published; and a node that
  published a later sample has finished publishing every topic of sample k. The samples proved
  that way and absent from the bag are *missing by stamps*. This is what reveals the tail of a
  publisher killed with SIGKILL before it could announce anything.

The sequence and stamp views see the same messages from two sides, so a topic's loss is the
larger of the two (and of the middleware's message-lost events), never their sum. Stamp gaps of
a realtime driver (samples it skipped and never published) are no loss in any of the three.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tsmc_ros import topics

# Sample topics and who publishes them: the driver's three, then the controller's answers.
DRIVER_SAMPLE_TOPICS: tuple[str, ...] = (topics.JOINT_STATES, topics.CLOCK, topics.GROUND_TRUTH)
CONTROLLER_STATE_TOPICS: tuple[str, ...] = (topics.REFERENCE, topics.TRACKING,
                                            topics.CONTROL_TERMS, topics.NETWORK)
SAMPLE_TOPICS: tuple[str, ...] = (*DRIVER_SAMPLE_TOPICS, topics.CURRENT_CMD,
                                  *CONTROLLER_STATE_TOPICS)
# Node status goes out from each node's start, before any recorder can have matched it: an
# unrecorded head there is the recording's start, not loss (holes and tails still count).
HEAD_EXEMPT: frozenset[str] = frozenset({topics.DIAGNOSTICS})
_MAX_SAMPLES = 50_000_000      # per run and topic (14 h at 1 kHz): stamp bitmaps stop beyond


@dataclass
class Stream:
    """The messages of one DDS writer on one topic, as received."""

    topic: str
    publisher: str           # node name from the graph ('' if unknown)
    first: int               # first sequence number received
    last: int
    late_join: bool          # the publisher existed before the recorder was ready
    received: int = 1
    holes: int = 0
    announced: int = 0       # largest ``published <topic>`` the publisher announced

    @property
    def head(self) -> int:
        return 0 if self.late_join or self.topic in HEAD_EXEMPT else self.first - 1

    @property
    def before_start(self) -> int:
        return self.first - 1 - self.head

    @property
    def tail(self) -> int:
        return max(0, self.announced - self.last)

    @property
    def lost(self) -> int:
        return self.holes + self.head + self.tail


@dataclass
class _Stamps:
    """Sample indices k = stamp / period received on one topic, one bitmap per run."""

    runs: list[bytearray] = field(default_factory=list)
    last: int = -1
    off: bool = False

    def add_many(self, ks: list[int]) -> None:
        """Mark each of ``ks`` in turn; a k below the last one starts a new run (a restart).
        One call per batch, not one per message (the recorder's path)."""
        runs, last = self.runs, self.last
        b = runs[-1] if runs else None
        for k in ks:
            if b is None or k < last:
                b = bytearray()
                runs.append(b)
            last = k
            if k >= _MAX_SAMPLES:
                self.off = True
                break
            if k >= len(b):
                b.extend(bytes(max(k + 1 - len(b), len(b))))
            b[k] = 1
        self.last = last


def _bits(b: bytearray, length: int) -> np.ndarray:
    """The bitmap ``b`` as a bool array of ``length`` (cut or padded with False): a copy, so
    that no buffer export keeps ``b`` from growing afterwards."""
    out = np.zeros(length, dtype=bool)
    m = min(len(b), length)
    if m:
        out[:m] = np.frombuffer(b, dtype=np.uint8, count=m) != 0
    return out


def _last(a: np.ndarray) -> int:
    """Index of the last True of ``a``, -1 if none."""
    if not a.any():
        return -1
    return len(a) - 1 - int(np.argmax(a[::-1]))


class LossLedger:
    """Collects sequence numbers, announcements and stamps; :meth:`report` sums them up.

    ``stream_key`` distinguishes several publishers of one topic where the message says who sent
    it (/diagnostics: the status name); on any other topic with more than one matched publisher
    at once the sequence check is switched off (:meth:`ambiguous`): rclpy hands no publisher id
    with a message, so their numbers cannot be told apart.
    """

    def __init__(self, period_ns: int = 1_000_000) -> None:
        self.period_ns = period_ns
        self.streams: dict[tuple[str, str], list[Stream]] = {}
        self.unchecked: set[str] = set()
        self.lost_events: dict[str, int] = {}
        self.unseen_announced: dict[tuple[str, str], int] = {}
        self._stamps: dict[str, _Stamps] = {t: _Stamps() for t in SAMPLE_TOPICS}

    # -- input ------------------------------------------------------------------------------
    def message(self, topic: str, seq: int | None, key: str = '') -> Stream | None:
        """Account one message; returns the new :class:`Stream` when one starts (the caller
        fills in ``publisher`` and ``late_join``), else None."""
        if seq is None or seq <= 0:
            return None
        lst = self.streams.setdefault((topic, key), [])
        cur = lst[-1] if lst else None
        if cur is not None and seq > cur.last:
            cur.holes += seq - cur.last - 1
            cur.last = seq
            cur.received += 1
            return None
        s = Stream(topic, '', seq, seq, False)
        lst.append(s)
        return s

    def messages(self, topic: str, seqs: list[int]) -> list[Stream]:
        """:meth:`message` of each of ``seqs`` (one topic, in arrival order, no stream key);
        the streams that started among them. A batch that continues the current stream (the
        normal case) costs one pass over it instead of a call per message."""
        lst = self.streams.get((topic, ''))
        cur = lst[-1] if lst else None
        if cur is not None and seqs and seqs[0] > cur.last and \
                all(a < b for a, b in zip(seqs, seqs[1:])):
            cur.holes += seqs[-1] - cur.last - len(seqs)
            cur.last = seqs[-1]
            cur.received += len(seqs)
            return []
        return [s for q in seqs if (s := self.message(topic, q)) is not None]

    def stamp(self, topic: str, stamp_ns: int) -> None:
        """Record the header stamp of a message on one of :data:`SAMPLE_TOPICS`."""
        self.stamps(topic, [stamp_ns])

    def stamps(self, topic: str, stamps_ns: list[int]) -> None:
        """:meth:`stamp` of each of ``stamps_ns`` (one topic, in arrival order)."""
        st = self._stamps.get(topic)
        if st is None or st.off:
            return
        p = self.period_ns
        st.add_many([s // p for s in stamps_ns if s >= 0 and not s % p])

    def announce(self, node: str, counts: dict[str, int]) -> None:
        """``node`` says it has published ``counts[topic]`` messages on each topic."""
        for topic, n in counts.items():
            lst = self.streams.get((topic, ''))
            cur = lst[-1] if lst else None
            if cur is None or (cur.publisher and cur.publisher != node):
                if n > 0 and cur is None:
                    key = (topic, node)
                    self.unseen_announced[key] = max(self.unseen_announced.get(key, 0), n)
                continue
            cur.announced = max(cur.announced, n)

    def ambiguous(self, topic: str) -> None:
        """More than one publisher on ``topic`` at once: no sequence check there."""
        self.unchecked.add(topic)

    def middleware_lost(self, topic: str, n: int) -> None:
        self.lost_events[topic] = self.lost_events.get(topic, 0) + n

    # -- evaluation -------------------------------------------------------------------------
    def missing_by_stamps(self) -> dict[str, int]:
        """Samples proved published (see the module text) and not received, per topic; only
        from each topic's first received sample of a run on (the head is the sequence
        numbers' business).

        Whole-array work on the bitmaps (boolean masks), linear in the run length: a recorder
        closes a bag of hours at 1 kHz in well under a second."""
        st = self._stamps
        nruns = max((len(s.runs) for s in st.values()), default=0)
        out = {t: 0 for t in SAMPLE_TOPICS}
        if any(s.off for s in st.values()):
            return out
        answer_topics = (topics.CURRENT_CMD, *CONTROLLER_STATE_TOPICS)
        for r in range(nruns):
            runs = {t: s.runs[r] if r < len(s.runs) else bytearray() for t, s in st.items()}
            # past the last sample received on any topic every bitmap is 0: cut them there
            length = max((b.rfind(1) + 1 for b in runs.values()), default=0)
            if length == 0:
                continue
            got = {t: _bits(b, length) for t, b in runs.items()}
            proven: dict[str, np.ndarray] = {}
            js = got[topics.JOINT_STATES].copy()
            for t in answer_topics:
                js |= got[t]
            proven[topics.JOINT_STATES] = js
            top = _last(js)
            if top >= 0:
                done = js.copy()
                done[top] = False            # a later sample went out after the others
                for t in (topics.CLOCK, topics.GROUND_TRUTH):
                    proven[t] = done
            cmd = got[topics.CURRENT_CMD].copy()
            for t in CONTROLLER_STATE_TOPICS:
                cmd |= got[t]
            proven[topics.CURRENT_CMD] = cmd
            top = _last(got[topics.CURRENT_CMD])
            if top >= 0:
                done = got[topics.CURRENT_CMD].copy()
                done[top] = False
                for t in CONTROLLER_STATE_TOPICS:
                    proven[t] = done
            for t, p in proven.items():
                lo = runs[t].find(1)         # the topic's first sample of this run
                if lo >= 0:
                    out[t] += int(np.count_nonzero(p[lo + 1:] & ~got[t][lo + 1:]))
        return out

    def report(self, recorded: list[str] | None = None) -> dict[str, Any]:
        """Per topic: ``lost`` (what the closing line counts) and its parts."""
        by_stamps = self.missing_by_stamps()
        names = set(recorded or []) | {t for t, _ in self.streams} | set(self.lost_events) \
            | {t for t, _ in self.unseen_announced}
        out: dict[str, Any] = {}
        for t in sorted(names):
            streams = [s for (tt, _), lst in self.streams.items() if tt == t for s in lst]
            checked = t not in self.unchecked
            seq = {'holes': sum(s.holes for s in streams), 'head': sum(s.head for s in streams),
                   'tail': sum(s.tail for s in streams)}
            unseen = sum(n for (tt, _), n in self.unseen_announced.items() if tt == t)
            seq_lost = (sum(seq.values()) if checked else 0) + unseen
            ev = self.lost_events.get(t, 0)
            lost = max(seq_lost, by_stamps.get(t, 0), ev)
            out[t] = {'lost': lost, **seq, 'never_received_of_announced': unseen,
                      'missing_by_stamps': by_stamps.get(t, 0), 'message_lost_events': ev,
                      'sequence_checked': checked,
                      'before_start': sum(s.before_start for s in streams),
                      'publishers': sorted({s.publisher or '?' for s in streams}),
                      'streams': len(streams)}
        return out


def summary_text(report: dict[str, Any]) -> str:
    """``/joint_states 7 (head 7), /clock 3 (tail 3)`` for the topics with loss, or ''."""
    parts = []
    for t, r in report.items():
        if not r['lost']:
            continue
        why = [f'{k} {r[k]}' for k in ('holes', 'head', 'tail') if r[k]]
        if r['never_received_of_announced']:
            why.append(f"announced, none received {r['never_received_of_announced']}")
        if r['missing_by_stamps']:
            why.append(f"by stamps {r['missing_by_stamps']}")
        if r['message_lost_events']:
            why.append(f"middleware {r['message_lost_events']}")
        parts.append(f"{t} {r['lost']} ({', '.join(why)})")
    return ', '.join(parts)
