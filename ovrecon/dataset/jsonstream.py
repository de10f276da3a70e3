"""Streaming reader for the top-level JSON arrays of nuScenes tables.

The trainval tables are ~1.5 GB of JSON; `iter_json_array` yields one row at a time while
holding only a read buffer (1 MiB plus the current row) in memory.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

from ovrecon.errors import CorruptFileError

_CHUNK = 1 << 20
_WHITESPACE = " \t\r\n"


def iter_json_array(path: str | os.PathLike, chunk_size: int = _CHUNK) -> Iterator[dict]:
    """Yield the elements of the JSON array stored in `path`, one at a time.

    Any malformed content (not UTF-8, nesting too deep to decode, invalid JSON) raises
    `CorruptFileError` naming the file.
    """
    path = Path(path)
    try:
        yield from _iter_json_array(path, chunk_size)
    except UnicodeDecodeError as exc:
        raise CorruptFileError(path, f"not UTF-8 text (byte {exc.start}: {exc.reason}); nuScenes tables are UTF-8 JSON") from None
    except RecursionError:
        raise CorruptFileError(path, "invalid JSON: values nested too deeply to decode") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise CorruptFileError(path, f"invalid JSON: {' '.join(str(exc).split())[:200]}") from None


def _iter_json_array(path: Path, chunk_size: int) -> Iterator[dict]:
    decoder = json.JSONDecoder()
    with open(path, encoding="utf-8") as f:
        buffer, pos, eof = "", 0, False

        def refill() -> bool:
            nonlocal buffer, pos, eof
            more = f.read(chunk_size)
            if not more:
                eof = True
                return False
            buffer, pos = buffer[pos:] + more, 0
            return True

        def next_char() -> str:
            nonlocal pos
            while True:
                pos = _skip(buffer, pos)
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
            try:
                obj, end = decoder.raw_decode(buffer, pos)
            except json.JSONDecodeError as exc:
                if refill():  # the value continues in the next chunk
                    continue
                raise CorruptFileError(path, f"invalid JSON near character {exc.pos}: {exc.msg}") from None
            if end == len(buffer) and not eof and refill():
                continue  # a number at the buffer's end may continue in the next chunk
            yield obj
            expect_value, empty, pos = False, False, end


def _skip(buffer: str, pos: int) -> int:
    n = len(buffer)
    while pos < n and buffer[pos] in _WHITESPACE:
        pos += 1
    return pos
