"""``ovrecon label``: the whole PBL pipeline over the keyframes of a scene."""

from __future__ import annotations

from pathlib import Path

import click

from ovrecon.cli.options import class_names, dataroot_option, out_option, run_directory, scale_options


def _parse_options(ctx, param, values):
    """KEY=VALUE pairs -> dict (numbers and booleans parsed)."""
    import yaml

    out = {}
    for item in values:
        if "=" not in item:
            raise click.BadParameter(f"expected KEY=VALUE, got '{item}'", ctx=ctx, param=param)
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            problem = " ".join(str(exc).split())
            raise click.BadParameter(f"{key.strip()}: not a plain value ({problem})", ctx=ctx, param=param) from None
        if not isinstance(out[key.strip()], (str, int, float, bool, type(None))):
            raise click.BadParameter(f"{key.strip()}: expected a number, boolean or string, got {value!r}",
                                     ctx=ctx, param=param)
    return out


@click.command()
@click.argument("scene", required=False)
@dataroot_option
@out_option("runs/<scene>")
@click.option("--boxes", type=click.Path(exists=True, path_type=Path), default=None,
              help="Import class-agnostic boxes (mmdet3d .pkl, nuScenes results JSON, ovrecon proposals) "
                   "instead of clustering the LiDAR.")
@click.option("--segmenter", type=click.Choice(["grabcut", "sam", "box"]), default="grabcut", show_default=True)
@click.option("--sam-model", default=None, help="SAM weights: a local directory or a model id in the HF cache.")
@click.option("--classifier", type=click.Choice(["shape-prior", "size-prior", "clip", "clip+shape-prior",
                                                "clip+size-prior"]), default="shape-prior", show_default=True)
@click.option("--clip-model", default=None, help="CLIP weights: a local directory or a model id in the HF cache.")
@click.option("--vocab", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Vocabulary YAML (default: the ten nuScenes classes, the paper's base/novel split).")
@click.option("--classes", callback=class_names, default=None, help="Extra classes, e.g. stroller,wheelchair.")
@click.option("--sweeps", type=click.IntRange(1, 20), default=10, show_default=True,
              help="LiDAR sweeps aggregated for clustering (fewer where the data has fewer); occlusion "
                   "tests and point prompts use the keyframe's own sweep.")
@click.option("--every", type=click.IntRange(1), default=1, show_default=True, help="Label every N-th keyframe.")
@click.option("--samples", default=None, help="Keyframes to label: tokens, indices or ranges (0,3-5).")
@click.option("--batch-size", type=click.IntRange(1), default=16, show_default=True, help="Crops per classifier batch.")
@click.option("--jobs", type=click.IntRange(1), default=1, show_default=True, help="Worker processes.")
@click.option("--segmenter-option", "segmenter_options", multiple=True, callback=_parse_options,
              help="KEY=VALUE option of the segmenter (repeatable), e.g. iterations=3.")
@click.option("--min-score", type=click.FloatRange(0.0, 1.0), default=None,
              help="Label only proposals scoring at least this (default: the calibrated confidence's own threshold "
                   "for clustered boxes, none for imported ones); proposals/ keep every box.")
@click.option("--raster-rule", type=click.Choice(["centre", "polygon"]), default="centre", show_default=True,
              help="BEV cells of a box: centre = cell centre in the footprint; polygon = CVT's and GaussianLSS's "
                   "cv2.fillPoly on rounded vertices, boundary included.")
@click.option("--occluded-min-points", type=click.IntRange(min=1), default=10, show_default=True,
              help="A box no camera sees but the LiDAR does (a car park's second row, hidden from the cameras "
                   "behind the first) is labeled from its points alone when it holds this many returns "
                   "(shape-prior classifier).")
@click.option("--drop-occluded", is_flag=True, help="Drop every box no camera sees (the paper's rule).")
@click.option("--force", is_flag=True, help="Redo keyframes already labeled.")
@scale_options
@click.option("--dry-run", is_flag=True, help="With --scenes: print the plan (`ovrecon plan`) and stop.")
def label(scene, dataroot, out, boxes, segmenter, sam_model, classifier, clip_model, vocab, classes, sweeps, every,
          samples, batch_size, jobs, segmenter_options, min_score, raster_rule, occluded_min_points, drop_occluded, force,
          dry_run, scale):
    """Label SCENE: proposals -> masks -> pruning -> open-vocabulary names -> BEV rasters.

    Without SCENE, the dataset's only scene (the bundled data_samples/ scene by default).
    Re-running skips finished keyframes; --force redoes them. With --scenes, many scenes into
    --out ROOT (ROOT/<scene>/ each), on --engine local (--jobs workers) or ray; exit code 3 when
    some scenes failed (see ROOT/summary.md).
    """
    import sys

    from ovrecon.cli.options import check_scale_usage
    from ovrecon.dataset import open_dataset
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.scene import label_scene
    from ovrecon.proposals.config import ClusterConfig

    check_scale_usage(scale, scene, out, {"--samples": samples})
    dataset = open_dataset(dataroot)
    scene = scene or (dataset.default_scene() if scale["scenes"] is None else None)
    if segmenter == "sam" and not sam_model:
        raise click.UsageError("--segmenter sam needs --sam-model PATH|ID (weights are never downloaded)")
    if "clip" in classifier and not clip_model:
        raise click.UsageError(f"--classifier {classifier} needs --clip-model PATH|ID (weights are never downloaded)")
    seg_options = dict(segmenter_options)
    if sam_model:
        seg_options["model"] = sam_model
    config = LabelConfig(segmenter=segmenter, segmenter_options=seg_options, classifier=classifier,
                         classifier_options={"model": clip_model} if clip_model else {}, batch_size=batch_size,
                         raster_rule=raster_rule, min_score=min_score,
                         occluded_min_points=None if drop_occluded else occluded_min_points)
    if scale["scenes"] is not None:
        from ovrecon.cli.many import label_many

        return label_many(dataset, scale, out, config, dry_run=dry_run, boxes=boxes,
                          cluster_config=ClusterConfig(nsweeps=sweeps), vocab_path=vocab, extra_classes=classes or (),
                          every=every, jobs=jobs, force=force, command=" ".join(["ovrecon", *sys.argv[1:]]))
    if dry_run:
        raise click.UsageError("--dry-run needs --scenes (see also `ovrecon plan`)")
    out = run_directory(out, scene, dataroot)
    summary = label_scene(dataset, scene, out, config, boxes=boxes, cluster_config=ClusterConfig(nsweeps=sweeps),
                          vocab_path=vocab, extra_classes=classes or (), every=every, samples=samples, jobs=jobs,
                          force=force, command=" ".join(["ovrecon", *sys.argv[1:]]))
    per = summary.report["labeling"]["seconds_per_keyframe"].get("total", 0.0)
    click.echo(f"{scene}: {summary.labeled} keyframe(s) labeled, {summary.skipped} already done, "
               f"{summary.boxes} boxes ({per:.2f} s per keyframe) -> {summary.run}", err=True)
    click.echo(str(summary.run))
