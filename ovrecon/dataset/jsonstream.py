"""Streaming reader for the top-level JSON arrays of nuScenes tables.

The trainval tables are ~1.5 GB of JSON; `iter_json_array` yields one row at a time while
holding only a read buffer (1 MiB plus the current row) in memory.

Corrupt or endless input stays linear in time and bounded in memory: one row may hold at most
`MAX_ROW_CHARS` characters (16 Mi; the largest nuScenes row is a few kB), the read-ahead for an
unfinished row doubles each time (so a row of n characters is decoded O(log n) times, not n / 1 MiB
times), whitespace is skipped by a regular expression, and a character that cannot start a JSON
value fails at once. A 300 MB table of NUL bytes or one unterminated string fails within a second
and a few tens of MB.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

from ovrecon.errors import CorruptFileError

_CHUNK = 1 << 20
MAX_ROW_CHARS = 16 << 20
_WHITESPACE = re.compile(r"[ \t\r\n]*")
_VALUE_START = frozenset('{["-0123456789tfnNI')  # NaN, Infinity: Python's decoder accepts them


def iter_json_array(path: str | os.PathLike, chunk_size: int = _CHUNK, max_row_chars: int = MAX_ROW_CHARS) -> Iterator[dict]:
    """Yield the elements of the JSON array stored in `path`, one at a time.

    Any malformed content (not UTF-8, nesting too deep to decode, invalid JSON, a row longer than
    `max_row_chars` characters) raises `CorruptFileError` naming the file.
    """
    path = Path(path)
    try:
        yield from _iter_json_array(path, chunk_size, max_row_chars)
    except UnicodeDecodeError as exc:
        raise CorruptFileError(path, f"not UTF-8 text (byte {exc.start}: {exc.reason}); nuScenes tables are UTF-8 JSON") from None
    except RecursionError:
        raise CorruptFileError(path, "invalid JSON: values nested too deeply to decode") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise CorruptFileError(path, f"invalid JSON: {' '.join(str(exc).split())[:200]}") from None


def _iter_json_array(path: Path, chunk_size: int, max_row_chars: int) -> Iterator[dict]:
    decoder = json.JSONDecoder()
    with open(path, encoding="utf-8") as f:
        buffer, pos, eof, row = "", 0, False, 0

        def refill(at_least: int = chunk_size) -> bool:
            nonlocal buffer, pos, eof
            more = f.read(max(chunk_size, at_least))
            if not more:
                eof = True
                return False
            buffer, pos = buffer[pos:] + more, 0
            return True

        def grow() -> bool:
            """Read more for the unfinished value at `pos`: as much again as it holds (doubling), up to the row limit."""
            pending = len(buffer) - pos
            if pending > max_row_chars:
                raise CorruptFileError(path, f"row {row}: no complete JSON value within {max_row_chars:,} characters "
                                             "(corrupt, or not a nuScenes table)")
            return refill(pending)

        def next_char() -> str:
            nonlocal pos
            while True:
                pos = _WHITESPACE.match(buffer, pos).end()
                if pos < len(buffer):
                    return buffer[pos]
                if not refill():
                    return ""

        if next_char() != "[":
            raise CorruptFileError(path, "not a JSON array (a nuScenes table must start with '[')")
        pos += 1
        expect_value, empty = True, True
        while True:
            char = next_char()
            if char == "":
                raise CorruptFileError(path, "truncated JSON: the array is never closed")
            if char == "]":
                if expect_value and not empty:
                    raise CorruptFileError(path, "invalid JSON: trailing ',' before ']'")
                return
            if char == ",":
                if expect_value:
                    raise CorruptFileError(path, "invalid JSON: unexpected ','")
                expect_value, pos = True, pos + 1
                continue
            if not expect_value:
                raise CorruptFileError(path, f"invalid JSON: expected ',' or ']', got {char!r}")
            if char not in _VALUE_START:
                raise CorruptFileError(path, f"invalid JSON: row {row} starts with {char!r}, which begins no JSON value")
            try:
                obj, end = decoder.raw_decode(buffer, pos)
            except json.JSONDecodeError as exc:
                if grow():  # the value continues in the next chunk
                    continue
                raise CorruptFileError(path, f"invalid JSON near character {exc.pos}: {exc.msg}") from None
            if end == len(buffer) and not eof and grow():
                continue  # a number at the buffer's end may continue in the next chunk
            yield obj
            expect_value, empty, pos, row = False, False, end, row + 1
