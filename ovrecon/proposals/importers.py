"""Imported proposals: mmdet3d info pickles (UNION), nuScenes detection results, ovrecon's own JSON.

Every importer returns ``{sample_token: [Proposal, ...]}`` for the samples it is given, boxes in
each sample's ego frame, and only for those samples. Boxes with a non-positive or non-finite
size, position or rotation are skipped with a logged warning (counted per file); a file that
holds none of the given samples' tokens is an error, since it almost surely belongs to another
scene or split.

Convention:
    - mmdet3d v1.x infos: ``data_list[i]["token"]``; ``data_list[i]["instances"][j]["bbox_3d"]`` =
      ``[x, y, z, l, w, h, yaw]`` in the **LiDAR** frame, z the box centre (verified on the real
      fixture), moved to ego with the sample's ``T_ego_lidar``; the score is
      ``bbox_score_3d`` or ``score`` when present (else 1), ``num_lidar_pts`` the point count.
    - nuScenes detection results (the official submission format):
      ``{"meta": {...}, "results": {sample_token: [{"sample_token", "translation", "size" (wlh),
      "rotation" (wxyz), "velocity", "detection_name", "detection_score", "attribute_name"}]}}``
      in the **global** frame, moved to ego with the sample's ``T_global_ego``.
    - ovrecon proposals: one ``proposals/<sample>.json`` file or a folder of them.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError, OvreconError
from ovrecon.geometry import Box3D, RigidTransform
from ovrecon.proposals.model import Proposal, ProposalSet, read_proposals

if TYPE_CHECKING:
    from ovrecon.dataset.model import Sample

log = logging.getLogger(__name__)


def load_imported_proposals(path: str | os.PathLike, samples: Sequence["Sample"]) -> dict[str, list[Proposal]]:
    """Return {sample_token: proposals (ego frame)} read from `path`, whatever its format.

    ``.pkl`` is an mmdet3d info pickle, a folder or a JSON with ``"proposals"`` is ovrecon's
    own format, a JSON with ``"results"`` is a nuScenes detection-results file. Samples the file
    does not mention get no entry (the caller decides whether to cluster them instead).
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError(path, "boxes file not found")
    if path.is_dir():
        return import_proposals_json(path, samples)
    if path.suffix == ".pkl":
        return import_mmdet3d_pkl(path, samples)
    data = _read_json(path)
    if isinstance(data, dict) and "results" in data:
        return import_nuscenes_results(path, samples, data=data)
    if isinstance(data, dict) and "proposals" in data:
        return import_proposals_json(path, samples)
    raise CorruptFileError(path, "unknown boxes format: expected an mmdet3d .pkl, a nuScenes results JSON "
                                 "(with 'results') or an ovrecon proposals JSON (with 'proposals')")


def import_mmdet3d_pkl(path: str | os.PathLike, samples: Sequence["Sample"]) -> dict[str, list[Proposal]]:
    """Return {sample_token: proposals} from an mmdet3d v1.x info pickle (UNION's output format)."""
    from ovrecon.dataset.mmdet3d import load_info_pickle

    path = Path(path)
    infos = load_info_pickle(path)
    if isinstance(infos, dict) and "infos" in infos and "data_list" not in infos:
        return _import_v0_infos(path, infos, samples)
    data_list = infos.get("data_list") if isinstance(infos, dict) else None
    if not isinstance(data_list, list):
        raise CorruptFileError(path, "not an mmdet3d info pickle (no 'data_list' list of v1.x, no 'infos' of v0.x)")
    by_token = {s.token: s for s in samples}
    entries = {str(e.get("token")): e for e in data_list if isinstance(e, dict)}
    _check_overlap(path, entries.keys(), by_token)
    source = f"mmdet3d:{path.name}"
    version = (infos.get("metainfo") or {}).get("info_version") if isinstance(infos.get("metainfo"), dict) else None
    log.info("%s: mmdet3d infos (info_version %s): boxes read as [x, y, z, l, w, h, yaw] in the LiDAR frame",
             path, version if version is not None else "not given")

    def to_proposal(sample, inst):
        box = Box3D.from_mmdet3d(np.asarray(inst["bbox_3d"], float), "lidar").transform(_as_lidar(sample.T_ego_lidar))
        score = float(inst.get("bbox_score_3d", inst.get("score", 1.0)))
        return Proposal(box, score, source, int(inst.get("num_lidar_pts", -1)))

    return _convert(path, {t: e.get("instances") for t, e in entries.items()}, by_token, to_proposal, "instance")


def _import_v0_infos(path: Path, content: dict, samples: Sequence["Sample"]) -> dict[str, list[Proposal]]:
    """{sample_token: proposals} of a v0.x info pickle's ``gt_boxes``, read as `MMDet3DInfosV0` reads them."""
    from ovrecon.dataset.mmdet3d_v0 import MMDet3DInfosV0

    reader = MMDet3DInfosV0(path, content=content)
    by_token = {s.token: s for s in samples}
    entries = {str(e.get("token")): (i, e) for i, e in enumerate(reader.entries)}
    _check_overlap(path, entries.keys(), by_token)
    source = f"mmdet3d:{path.name}"
    log.info("%s: mmdet3d v0.x infos: gt_boxes read as %s in the LiDAR frame", path,
             "[x, y, z, w, l, h, -yaw - pi/2]" if reader.legacy_boxes else "[x, y, z, l, w, h, yaw]")
    out = {}
    for token, sample in by_token.items():
        if token not in entries:
            continue
        i, info = entries[token]
        record = f"infos[{i}]"
        T_ego_lidar = reader._pose(record, info, "lidar2ego", "ego", "lidar")
        scores = np.asarray(info.get("score", np.ones(len(info.get("gt_boxes", [])))), float).reshape(-1)
        annotations = reader._annotations(info, record, token, T_ego_lidar)
        if len(scores) != len(annotations):
            raise CorruptFileError(path, f"{record}: score: expected {len(annotations)} scores, got {len(scores)}")
        out[token] = [Proposal(a.box, float(sc), source, a.num_lidar_pts) for a, sc in zip(annotations, scores)]
    return out


def import_nuscenes_results(path: str | os.PathLike, samples: Sequence["Sample"],
                            data: dict | None = None) -> dict[str, list[Proposal]]:
    """Return {sample_token: proposals} from a nuScenes detection-results JSON (global frame)."""
    path = Path(path)
    data = _read_json(path) if data is None else data
    results = data.get("results") if isinstance(data, dict) else None
    if not isinstance(results, dict):
        raise CorruptFileError(path, "not a nuScenes detection-results file ('results' must map sample tokens to lists)")
    by_token = {s.token: s for s in samples}
    _check_overlap(path, results.keys(), by_token)
    source = f"nuscenes-results:{path.name}"
    log.info("%s: nuScenes detection results: boxes read in the global frame (translation, size wlh, rotation wxyz)",
             path)

    def to_proposal(sample, rec):
        box = Box3D(np.asarray(rec["translation"], float), np.asarray(rec["size"], float),
                    np.asarray(rec["rotation"], float), "global").transform(sample.T_global_ego.inverse())
        return Proposal(box, float(rec.get("detection_score", 1.0)), source, -1)

    return _convert(path, results, by_token, to_proposal, "result")


def _convert(path: Path, records_by_token: dict, by_token: dict, to_proposal, what: str) -> dict[str, list[Proposal]]:
    """Return {token: proposals} of the records of the scene's samples; invalid records are skipped and counted."""
    out, skipped = {}, 0
    for token, records in records_by_token.items():
        sample = by_token.get(token)
        if sample is None:
            continue
        if records is None:
            records = []
        if not isinstance(records, list):
            raise CorruptFileError(path, f"sample {token}: expected a list of {what}s, got {type(records).__name__}")
        proposals = []
        for j, record in enumerate(records):
            if not isinstance(record, dict):
                raise CorruptFileError(path, f"sample {token}: {what} {j}: expected an object, got {type(record).__name__}")
            try:
                proposals.append(to_proposal(sample, record))
            except (OvreconError, KeyError, TypeError, ValueError) as exc:
                skipped += 1
                log.debug("%s: sample %s %s %d skipped: %s", path, token, what, j, exc)
        out[token] = proposals
    if skipped:
        log.warning("%s: skipped %d box(es) with invalid values (zero/negative size, NaN, ...)", path, skipped)
    _check_frame(path, out)
    return out


def _check_frame(path: Path, proposals: dict[str, list[Proposal]], max_median: float = 150.0) -> None:
    """Refuse boxes that land far from the ego once converted: they were written in another frame.

    A LiDAR or ego frame read as global (or the reverse) puts the boxes hundreds of metres or
    kilometres away; real detections have a median distance of a few tens of metres.
    """
    distances = [float(np.hypot(*p.box.center[:2])) for ps in proposals.values() for p in ps]
    if distances and float(np.median(distances)) > max_median:
        raise InvalidValueError(
            f"{path}: the boxes lie a median {np.median(distances):.0f} m from the ego after conversion "
            f"(expected tens of metres): written in another frame than this format's?")


def import_proposals_json(path: str | os.PathLike, samples: Sequence["Sample"]) -> dict[str, list[Proposal]]:
    """Return {sample_token: proposals} from an ovrecon proposals file or a folder of them."""
    path = Path(path)
    files = sorted(p for p in path.glob("*.json") if not p.name.startswith(".")) if path.is_dir() else [path]
    sets: list[ProposalSet] = [read_proposals(f) for f in files]
    by_token = {s.token for s in samples}
    _check_overlap(path, [s.sample_token for s in sets], by_token)
    return {s.sample_token: list(s.proposals) for s in sets if s.sample_token in by_token}


def _as_lidar(T_ego_lidar: RigidTransform) -> RigidTransform:
    """Return the transform with its source frame named 'lidar' (readers may name it 'lidar' or 'LIDAR_TOP')."""
    return T_ego_lidar if T_ego_lidar.from_frame == "lidar" else RigidTransform(T_ego_lidar.matrix, "ego", "lidar")


def _check_overlap(path: Path, tokens: Iterable[str], wanted) -> None:
    tokens = list(tokens)
    hits = sum(1 for t in tokens if t in wanted)
    if tokens and hits == 0:
        raise InvalidValueError(
            f"{path}: none of its {len(tokens)} sample token(s) belong to the scene's {len(wanted)} sample(s) "
            f"(first: {tokens[0]}); wrong scene or split?")
    if not tokens:
        log.warning("%s: holds no samples", path)
    missing = [t for t in wanted if t not in set(tokens)]
    if tokens and missing:
        log.warning("%s: no boxes for %d of the scene's %d sample(s)", path, len(missing), len(wanted))


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CorruptFileError(path, f"invalid JSON: {exc}") from None
