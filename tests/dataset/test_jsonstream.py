"""The streaming table reader on corrupt or endless input: linear time, bounded memory, one-line errors."""

from __future__ import annotations

import json

import pytest

import ovrecon.dataset.jsonstream as jsonstream
from ovrecon.dataset.jsonstream import iter_json_array
from ovrecon.errors import CorruptFileError


def test_a_row_longer_than_the_chunk_is_read_whole(tmp_path):
    rows = [{"token": "a", "text": "x" * 5000}, {"token": "b", "n": 12345678901234567890}]
    path = tmp_path / "t.json"
    path.write_text(json.dumps(rows))
    assert list(iter_json_array(path, chunk_size=97)) == rows


def test_a_row_beyond_the_limit_is_refused(tmp_path):
    path = tmp_path / "t.json"
    path.write_text('[{"token": "a"}, {"token": "' + "y" * 5000 + '"}]')
    with pytest.raises(CorruptFileError, match=r"t.json: row 1: no complete JSON value within 1,000 characters"):
        list(iter_json_array(path, chunk_size=64, max_row_chars=1000))


def test_the_read_ahead_doubles(tmp_path, monkeypatch):
    """An unfinished row of n characters is decoded O(log n) times, not n / chunk times (the old quadratic)."""
    path = tmp_path / "t.json"
    path.write_text('[{"token": "' + "z" * 200_000 + '"}]')
    calls = []
    real = jsonstream.json.JSONDecoder.raw_decode

    def counting(self, s, idx=0):
        calls.append(idx)
        return real(self, s, idx)

    monkeypatch.setattr(jsonstream.json.JSONDecoder, "raw_decode", counting)
    assert len(list(iter_json_array(path, chunk_size=100))) == 1
    assert len(calls) < 20  # 200 kB in 100-character chunks was 2000 decodes


@pytest.mark.parametrize("content, words", [
    (b"[" + b"\0" * 10_000, "row 0 starts with '\\x00', which begins no JSON value"),
    (b'[{"token": "a"}, @', "row 1 starts with '@'"),
    (b"[" + b" " * 100_000, "truncated JSON: the array is never closed"),
])
def test_garbage_fails_at_once(tmp_path, content, words):
    path = tmp_path / "t.json"
    path.write_bytes(content)
    with pytest.raises(CorruptFileError) as info:
        list(iter_json_array(path, chunk_size=128))
    assert words in str(info.value)


def test_whitespace_around_rows_is_skipped(tmp_path):
    path = tmp_path / "t.json"
    path.write_text("[\n " + " " * 3000 + '{"token": "a"}\t,\r\n {"token": "b"}' + " " * 3000 + "]")
    assert [r["token"] for r in iter_json_array(path, chunk_size=50)] == ["a", "b"]
