"""``tsmc recover BAG [--out DIR]``: rewrite the bag of a killed recorder as a closed one.

A recorder killed with SIGKILL (the OOM killer, a power cut) leaves its MCAP file without
summary and footer, and no ``metadata.yaml``. ``tsmc_ros.io.bag`` reads such a file up to its
last complete chunk; this tool writes what it reads into a new, closed bag with
:class:`~tsmc_ros.io.bag.BagWriter`: summary and footer, ``metadata.yaml``, the same topics with
their recorded message definitions, type hashes and QoS, and the ``tsmc_ros`` record where the
file still holds one (a killed recorder writes it only when closing), plus ``recovered`` (what
was read from where) in its custom data. It prints the messages recovered per topic; the tail
after the last complete chunk is lost, and the tool says how many bytes that was.

The new bag goes to ``--out`` (default ``<BAG>_recovered`` next to BAG); an existing directory
is never overwritten (exit 2). It is written into a hidden temporary directory beside the
target and renamed into place when closed, so an interrupted run leaves nothing under the
target's name (a SIGKILL of this tool leaves the hidden ``.<name>.partial-<pid>`` directory,
which can be deleted). A bag that is complete (every file closed, metadata.yaml present) is
left alone: exit 0, nothing written.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
from pathlib import Path
from typing import Any

from tsmc_ros.errors import BagError, TsmcError
from tsmc_ros.io.bag import BagInfo, BagWriter, QosProfile, iter_raw, read_info, verify

PROG = 'tsmc recover'


def default_out(bag: Path) -> Path:
    """``<bag>_recovered`` next to the bag directory (or next to a single .mcap file)."""
    bag = Path(bag)
    return bag.parent / f'{bag.name if bag.is_dir() else bag.stem}_recovered'


def _qos(topic: str, entries: Any) -> list[QosProfile]:
    """The recorded offered QoS as profiles; an unreadable entry is dropped (with it, a reader
    would discard the channel), not invented."""
    out = []
    for e in entries if isinstance(entries, list) else []:
        try:
            out.append(QosProfile.from_dict(e))
        except (KeyError, TypeError, ValueError):
            print(f'{PROG}: note: {topic}: unreadable QoS entry {e!r} left out', file=sys.stderr)
    return out


def is_complete(bag: Path, info: BagInfo) -> bool:
    """Every file closed and, for a directory, its metadata.yaml there."""
    return not info.recovered and (bag.is_file() or (bag / 'metadata.yaml').is_file())


def rewrite(bag: Path, info: BagInfo, out: Path) -> dict[str, int]:
    """Write every message of ``bag`` that can be read into the closed bag ``out`` (which must
    not exist), atomically: in a temporary directory beside it, renamed when closed. Returns
    the messages written per topic."""
    tmp = out.parent / f'.{out.name}.partial-{os.getpid()}'
    tmp.mkdir(parents=True)
    try:
        target = tmp / out.name     # BagWriter names the files after the directory
        w = BagWriter(target)
        for t, msgtype in info.topics.items():
            w.add_topic(t, msgtype, _qos(t, info.qos.get(t)),
                        definition=info.definitions.get(t) or None,
                        type_hash=info.type_hashes.get(t) or None)
        for m in iter_raw(bag):
            w.write(m.topic, m.data, m.log_time, m.publish_time, m.sequence)
        custom: dict[str, Any] = dict(info.custom)
        if not (custom.get('controller_type') or custom.get('run_name')):
            custom['run_name'] = info.run_name      # keep the original's name for the tables
        custom['recovered'] = {
            'from': str(bag),
            'files': [{'path': str(r.path), 'messages': r.messages, 'end': r.end,
                       'size': r.size, 'stopped': r.stopped} for r in info.recovery]}
        w.set_custom(custom)
        w.close()
        if out.exists():            # appeared while we wrote: still never overwrite it
            raise BagError(f'{out} appeared while recovering; the copy is not kept: run again '
                           'with another --out')
        target.rename(out)
        return {t.name: t.count for t in w.topics.values()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """``tsmc recover BAG [--out DIR]``."""
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    ap.add_argument('bag', type=Path, help='bag directory or .mcap file')
    ap.add_argument('--out', type=Path,
                    help='directory of the recovered bag (default: <BAG>_recovered next to it)')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    bag: Path = args.bag
    prev = signal.getsignal(signal.SIGTERM)

    def on_signal(signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt      # SIGTERM cleans up like Ctrl-C
    if prev is not None:             # None: not installed from Python; leave it alone
        signal.signal(signal.SIGTERM, on_signal)
    try:
        info = read_info(bag)
        verify(bag)                  # a closed file with a damaged chunk is no kill artifact
        if is_complete(bag, info):
            print(f'{PROG}: {bag} is complete (every file closed, with summary and footer'
                  f'{"" if bag.is_file() else ", metadata.yaml present"}): nothing to recover')
            return 0
        out: Path = args.out or default_out(bag)
        if out.exists():
            raise BagError(f'{out} exists; give another --out or remove it (it is never '
                           'overwritten)')
        for r in info.recovery:
            print(f'{PROG}: {r.describe()}')
        if not info.recovery:
            print(f'{PROG}: {bag} has no metadata.yaml (its recorder was killed while closing?); '
                  'every file is closed, nothing is lost')
        counts = rewrite(bag, info, out)
    except TsmcError as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 2            # bad input (a missing, broken or foreign bag): exit 2 as every tool
    except OSError as exc:          # the disk, not the bag: full, read-only, no permission
        print(f'{PROG}: error: {exc}; nothing written', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted; nothing written', file=sys.stderr)
        return 130
    finally:
        if prev is not None:
            signal.signal(signal.SIGTERM, prev)
    width = max(map(len, counts), default=0)
    print(f'{PROG}: wrote {out} (closed: summary, footer, metadata.yaml), '
          f'{sum(counts.values())} messages:')
    for t, n in sorted(counts.items()):
        print(f'  {t:<{width}}  {n}')
    for r in info.recovery:
        if r.size > r.end and not r.data_complete:
            print(f'{PROG}: {r.path}: {r.size - r.end} bytes after byte {r.end} were not '
                  'readable (a record cut by the kill)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
