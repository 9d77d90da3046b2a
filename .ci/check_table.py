"""CI: the Table I that `make demo` wrote equals the README's Table I block, cell by cell."""
from __future__ import annotations

import difflib
import re
import sys
from pathlib import Path

BEGIN, END = '<!-- table-one:begin -->', '<!-- table-one:end -->'


def rows(text: str) -> list[str]:
    """The table's lines: heading and rule first, then the rows sorted (table.md lists the
    controllers in the order they ran, the README in its own order)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip().startswith('|')]
    return lines[:2] + sorted(lines[2:])


def main(readme: str, table: str) -> int:
    text = Path(readme).read_text()
    m = re.search(re.escape(BEGIN) + r'\n(.*?)\n' + re.escape(END), text, re.S)
    if not m:
        print(f'check_table: {readme} has no {BEGIN} ... {END} block', file=sys.stderr)
        return 1
    want = rows(m.group(1))
    try:
        got = rows(Path(table).read_text())
    except OSError as exc:
        print(f'check_table: cannot read {table}: {exc}', file=sys.stderr)
        return 1
    if got != want:
        print(f'check_table: {table} differs from the Table I of {readme}:', file=sys.stderr)
        sys.stderr.writelines(l + '\n' for l in difflib.unified_diff(
            want, got, readme, table, lineterm=''))
        return 1
    print(f'check_table: {table} equals the Table I of {readme} ({len(want) - 2} rows)')
    return 0


if __name__ == '__main__':
    if len(sys.argv) != 3:
        sys.exit('usage: python .ci/check_table.py README.md results/table.md')
    sys.exit(main(*sys.argv[1:]))
