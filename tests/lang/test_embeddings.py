"""Instance embeddings files: round trip, bad files, finding the CLIP backend of a combination."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import CorruptFileError, MissingFileError, RunDirectoryError
from ovrecon.lang.embeddings import (
    clip_backend, read_instance_embeddings, read_run_embeddings, write_instance_embeddings,
)


def test_round_trip_and_run_reader(tmp_path):
    rng = np.random.default_rng(0)
    emb, text = rng.normal(size=(3, 8)).astype(np.float32), rng.normal(size=(2, 8)).astype(np.float32)
    write_instance_embeddings(tmp_path / "embeddings" / "tok.npz", [0, 2, 5], emb, text, ["car", "bus"])
    back = read_instance_embeddings(tmp_path / "embeddings" / "tok.npz")
    assert back.box_index.tolist() == [0, 2, 5] and back.classes == ("car", "bus") and back.dim == 8
    np.testing.assert_array_equal(back.embedding, emb)
    np.testing.assert_array_equal(back.text_embedding, text)
    write_instance_embeddings(tmp_path / "embeddings" / "empty.npz", [], np.zeros((0, 8)), text, ["car", "bus"])
    assert set(read_run_embeddings(tmp_path)) == {"tok", "empty"}
    write_instance_embeddings(tmp_path / "embeddings" / "other.npz", [0], np.zeros((1, 4)), text[:, :4], ["car", "bus"])
    with pytest.raises(RunDirectoryError, match=r"has dimension \d and classes"):
        read_run_embeddings(tmp_path)


def test_bad_files(tmp_path):
    with pytest.raises(RunDirectoryError, match=r"embeddings: no instance embeddings; label the scene with --classifier clip"):
        read_run_embeddings(tmp_path)
    with pytest.raises(MissingFileError, match=r"x\.npz: instance embeddings not found"):
        read_instance_embeddings(tmp_path / "x.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(CorruptFileError, match=r"junk\.npz: unreadable instance embeddings"):
        read_instance_embeddings(tmp_path / "junk.npz")
    np.savez(tmp_path / "part.npz", box_index=np.zeros(1))
    with pytest.raises(CorruptFileError, match=r"part\.npz: instance embeddings: missing arrays \['embedding', "):
        read_instance_embeddings(tmp_path / "part.npz")
    np.savez(tmp_path / "bad.npz", box_index=np.zeros(2, np.int32), embedding=np.zeros((3, 4)),
             text_embedding=np.zeros((1, 4)), classes=np.asarray(["car"]))
    with pytest.raises(CorruptFileError, match=r"bad\.npz: inconsistent instance embeddings: embedding: expected \[2, D\]"):
        read_instance_embeddings(tmp_path / "bad.npz")


def test_clip_backend_is_found_inside_combinations():
    from ovrecon.classify.combine import CombinedClassifier
    from ovrecon.classify.size_prior import SizePriorClassifier

    class FakeClip(SizePriorClassifier):
        def take_embeddings(self):
            return {}

        def text_embeddings(self, vocab):
            return np.zeros((len(vocab), 2))

    size, clip = SizePriorClassifier(), FakeClip()
    assert clip_backend(size) is None
    assert clip_backend(clip) is clip
    assert clip_backend(CombinedClassifier([(size, 1.0), (clip, 0.5)])) is clip


@pytest.mark.parametrize("box_index", [[-1], [0, 0], [10**9]])
def test_box_index_out_of_bounds_is_refused_before_allocating(tmp_path, box_index):
    np.savez(tmp_path / "b.npz", box_index=np.asarray(box_index, np.int64), embedding=np.zeros((len(box_index), 4)),
             text_embedding=np.zeros((1, 4)), classes=np.asarray(["car"]))
    with pytest.raises(CorruptFileError, match=r"b\.npz: instance embeddings: box_index must be distinct values in "
                                               r"\[0, 100000\)"):
        read_instance_embeddings(tmp_path / "b.npz")
