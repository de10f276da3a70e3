"""Proposals for every keyframe of a scene, written into a run directory (resumable)."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ovrecon.errors import RunDirectoryError
from ovrecon.progress import progress
from ovrecon.proposals.cluster import propose_sample
from ovrecon.proposals.config import ClusterConfig
from ovrecon.proposals.model import ProposalSet, write_proposals
from ovrecon.run import RunDirectory

if TYPE_CHECKING:
    from ovrecon.dataset.model import Scene

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ProposeSummary:
    """What `propose_scene` did: samples written and skipped (already done), proposals written, seconds."""

    written: int
    skipped: int
    proposals: int
    seconds: float
    source: str


def propose_scene(scene: "Scene", run: RunDirectory, config: ClusterConfig | None = None,
                  boxes: str | os.PathLike | None = None, dataroot: str | os.PathLike | None = None,
                  force: bool = False, command: str | None = None, vocab=None) -> ProposeSummary:
    """Write ``RUN/proposals/<sample>.json`` for every keyframe of `scene`; return a summary.

    With `boxes` (an mmdet3d .pkl, nuScenes results JSON or ovrecon proposals) the imported
    boxes are written, else the LiDAR of the whole scene is clustered with `config`, tracked and
    completed amodally with the size priors of `vocab` (`propose_scene_boxes`). Samples already written are
    skipped unless `force`; a run proposed before with a different source or config is a
    `RunDirectoryError` unless `force` (mixing them would make the run's outputs inconsistent).
    """
    config = config or ClusterConfig()
    source = f"import:{Path(boxes).name}" if boxes is not None else "cluster"
    from ovrecon.proposals.complete import CompletionConfig
    from ovrecon.proposals.track import TrackConfig

    stage_config = {"source": source, "boxes": os.fspath(boxes) if boxes is not None else None,
                    "cluster": config.to_dict() if boxes is None else None,
                    "track": TrackConfig().to_dict() if boxes is None else None,
                    "completion": CompletionConfig().to_dict() if boxes is None else None}
    previous = run.stage_config("proposals")
    done_before = run.samples_done("proposals")
    if previous is not None and previous != stage_config and done_before and not force:
        raise RunDirectoryError(
            f"{run.root}: proposals were made with another source/config ({previous.get('source')}); "
            "use --force to redo them or another --out")
    imported = None
    if boxes is not None:
        from ovrecon.proposals.importers import load_imported_proposals

        imported = load_imported_proposals(boxes, scene.samples)
    samples = list(scene.samples)  # imported boxes are written for every keyframe
    if imported is None:  # clustering needs the LiDAR
        from ovrecon.dataset.model import split_by_lidar, warn_skipped

        samples, skipped_files = split_by_lidar(scene.samples)
        warn_skipped(log, "propose", scene.name, skipped_files, len(scene.samples))
    run.start(command=command, dataroot=os.fspath(dataroot) if dataroot is not None else None, scene=scene.name)
    run.update_manifest(stage="proposals", config=stage_config,
                        stage_info={"status": "running", "total": len(samples)})
    start = time.perf_counter()
    written = skipped = count = 0
    scene_boxes = None
    if imported is None and (force or not all(run.is_done(s.token, "proposals") for s in samples)):
        from ovrecon.proposals.complete import propose_scene_boxes

        result = propose_scene_boxes(samples, config, vocab)
        scene_boxes = result.proposals
        log.info("propose %s: %s", scene.name, ", ".join(f"{k} {v}" for k, v in sorted(result.counts.items())))
    for sample in progress(samples, desc=f"propose {scene.name}"):
        if not force and run.is_done(sample.token, "proposals"):
            skipped += 1
            continue
        sample_imported = None
        if imported is not None:
            sample_imported = imported.get(sample.token)
            if sample_imported is None:
                log.warning("sample %s: no imported boxes, writing an empty proposal set", sample.token)
                sample_imported = []
        if sample_imported is not None:
            proposals = propose_sample(sample, config, imported=sample_imported)
        else:
            proposals = scene_boxes[sample.token]
        write_proposals(run.proposal_path(sample.token), ProposalSet(
            sample.token, source, tuple(proposals), stage_config["cluster"] or {}))
        written += 1
        count += len(proposals)
    seconds = time.perf_counter() - start
    run.update_manifest(stage="proposals", stage_info={
        "status": "done", "total": len(samples), "written": written, "skipped": skipped,
        "seconds": round(seconds, 3)})
    return ProposeSummary(written, skipped, count, seconds, source)
