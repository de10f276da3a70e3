import json
import logging

import numpy as np
import pytest

from ovrecon.bev.export import write_nuscenes_results
from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError
from ovrecon.geometry import Box3D
from ovrecon.labels import LabeledBox
from ovrecon.proposals import Proposal, ProposalSet, read_proposals, write_proposals
from ovrecon.proposals.importers import import_mmdet3d_pkl, load_imported_proposals
from proposals.synthetic_lidar import CARS, make_scene


def test_proposal_file_round_trip(tmp_path):
    ps = ProposalSet("tok0", "cluster", tuple(Proposal(b, 0.5, "cluster", 12) for b in CARS), {"nsweeps": 1})
    write_proposals(tmp_path / "tok0.json", ps)
    back = read_proposals(tmp_path / "tok0.json")
    assert back.sample_token == "tok0" and back.config == {"nsweeps": 1} and len(back.proposals) == 3
    for a, b in zip(ps.proposals, back.proposals):
        np.testing.assert_allclose(a.box.center, b.box.center)
        np.testing.assert_allclose(a.box.wxyz, b.box.wxyz)
        assert (a.score, a.num_points, a.source) == (b.score, b.num_points, b.source)


def test_proposal_rejects_bad_values(tmp_path):
    with pytest.raises(InvalidValueError, match="Proposal.box: must be in the 'ego' frame, got 'global'"):
        Proposal(Box3D.from_yaw([0, 0, 0], [1, 1, 1], 0, "global"))
    with pytest.raises(InvalidValueError, match="Proposal.score: must be finite, got nan"):
        Proposal(CARS[0], float("nan"))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sample_token": "t", "proposals": [{"center": [0, 0, 0], "wlh": [0, 1, 1], "wxyz": [1, 0, 0, 0]}]}))
    with pytest.raises(CorruptFileError, match=r"bad.json: proposal 0: wlh: values must be > 0"):
        read_proposals(bad)
    with pytest.raises(MissingFileError, match="proposals file not found"):
        read_proposals(tmp_path / "none.json")


def _labeled(boxes, label="car"):
    return [LabeledBox(b, label, 0.7, {}, 3, "test") for b in boxes]


def test_nuscenes_results_round_trip_through_global_frame(tmp_path):
    scene = make_scene(tmp_path, CARS)
    path = tmp_path / "results.json"
    write_nuscenes_results(path, {s.token: (_labeled(CARS), s.T_global_ego) for s in scene.samples})
    data = json.loads(path.read_text())
    assert set(data["results"]) == {"tok0", "tok1"} and data["results"]["tok0"][0]["detection_name"] == "car"
    imported = load_imported_proposals(path, scene.samples)
    for token in ("tok0", "tok1"):
        for a, p in zip(CARS, imported[token]):
            np.testing.assert_allclose(p.box.center, a.center, atol=1e-9)
            np.testing.assert_allclose(p.box.wlh, a.wlh)
            assert abs(np.sin(p.box.yaw - a.yaw)) < 1e-9 and p.score == 0.7 and p.source == "nuscenes-results:results.json"


def test_results_with_foreign_tokens_is_an_error(tmp_path):
    scene = make_scene(tmp_path, CARS, n_samples=1)
    path = tmp_path / "other.json"
    path.write_text(json.dumps({"meta": {}, "results": {"elsewhere": []}}))
    with pytest.raises(InvalidValueError, match=r"other.json: none of its 1 sample token\(s\) belong to the scene's 1 sample\(s\)"):
        load_imported_proposals(path, scene.samples)


def test_bad_boxes_are_skipped_with_a_warning(tmp_path, caplog):
    scene = make_scene(tmp_path, CARS, n_samples=1)
    good = {"translation": [100.0, 200.0, 1.0], "size": [2, 4, 1.5], "rotation": [1, 0, 0, 0], "detection_score": 0.9}
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"results": {"tok0": [good, {**good, "size": [0, 4, 1.5]},
                                                      {**good, "translation": [float("nan"), 0, 0]}]}}))
    with caplog.at_level(logging.WARNING):
        out = load_imported_proposals(path, scene.samples)
    assert len(out["tok0"]) == 1 and "skipped 2 box(es) with invalid values" in caplog.text


def test_unknown_format_and_bad_json(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{nope")
    with pytest.raises(CorruptFileError, match="x.json: invalid JSON"):
        load_imported_proposals(p, [])
    p.write_text("[]")
    with pytest.raises(CorruptFileError, match="unknown boxes format"):
        load_imported_proposals(p, [])


def test_ovrecon_proposals_folder_imports(tmp_path):
    scene = make_scene(tmp_path, CARS, n_samples=2)
    folder = tmp_path / "proposals"
    write_proposals(folder / "tok1.json", ProposalSet("tok1", "cluster", (Proposal(CARS[0], 0.3),)))
    out = load_imported_proposals(folder, scene.samples)
    assert list(out) == ["tok1"] and out["tok1"][0].score == 0.3


def test_mmdet3d_pickle_gt_boxes_land_in_the_ego_frame(real_pkl):
    from ovrecon.dataset import open_dataset

    scene = open_dataset(real_pkl).scenes()[0]
    opened = open_dataset(real_pkl).scene(scene.name)
    sample = opened.samples[0]
    out = import_mmdet3d_pkl(real_pkl, opened.samples)
    proposals = out[sample.token]
    assert len(proposals) == len(sample.annotations) == 69
    # The reader's GT annotations come from the same instances: the boxes must agree.
    for p, a in zip(proposals, sample.annotations):
        np.testing.assert_allclose(p.box.center, a.box.center, atol=1e-6)
        np.testing.assert_allclose(p.box.wlh, a.box.wlh, atol=1e-6)
    assert proposals[0].source == f"mmdet3d:{real_pkl.name}"


def test_import_refuses_records_that_are_not_objects_and_boxes_in_another_frame(tmp_path):
    from ovrecon.proposals.importers import import_nuscenes_results

    scene = make_scene(tmp_path, CARS, n_samples=1)
    sample = scene.samples[0]
    samples = [sample]
    bad = tmp_path / "results.json"
    bad.write_text(json.dumps({"results": {sample.token: [1, 2]}}))
    with pytest.raises(CorruptFileError, match=rf"results.json: sample {sample.token}: result 0: expected an object, got int"):
        import_nuscenes_results(bad, samples)
    bad.write_text(json.dumps({"results": {sample.token: "boxes"}}))
    with pytest.raises(CorruptFileError, match="expected a list of results, got str"):
        import_nuscenes_results(bad, samples)
    far = {"translation": [5000.0, 5000.0, 1.0], "size": [2, 4, 1.5], "rotation": [1, 0, 0, 0]}
    bad.write_text(json.dumps({"results": {sample.token: [far] * 3}}))
    with pytest.raises(InvalidValueError, match="median .* m from the ego after conversion"):
        import_nuscenes_results(bad, samples)


def test_proposals_file_of_another_version_is_refused(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"format": "ovrecon.proposals", "version": 7, "sample_token": "t", "proposals": []}))
    with pytest.raises(CorruptFileError, match="unsupported format 'ovrecon.proposals' version 7"):
        read_proposals(f)
    f.write_text(json.dumps({"sample_token": "t", "proposals": [3]}))
    with pytest.raises(CorruptFileError, match="proposal 0: expected an object, got int"):
        read_proposals(f)
