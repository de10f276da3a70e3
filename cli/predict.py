"""``ovrecon predict MODEL SCENE --out RUN``: the student's open-vocabulary BEV rasters of a scene."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from ovrecon.cli.options import class_names, class_names_or_none, dataroot_option


@click.command("predict")
@click.argument("model", type=click.Path(exists=True, path_type=Path))
@click.argument("scene", required=False)
@click.option("--classes", callback=class_names, default=None,
              help="Class names to predict, comma-separated (default: the training classes); new names are "
                   "embedded with the student's text encoder.")
@click.option("--text-model", default=None, help="Text encoder folder for new class names (default: the student's).")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--threshold", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=None,
              help="Probability threshold of the labels (default: the one distill chose on its --val scenes, "
                   "else 0.5).")
@click.option("--group-threshold", type=click.FloatRange(0, 10, min_open=True), default=None,
              help="Threshold of the exclusive classes' summed probability (default: the one distill chose on its "
                   "--val scenes, else --threshold).")
@click.option("--tta/--no-tta", default=None,
              help="Average the student over the four BEV mirrors (4x the compute; default: as its threshold "
                   "was calibrated on the --val scenes).")
@click.option("--exclusive", callback=class_names_or_none, default=None,
              help="Classes decoded as mutually exclusive, comma-separated, or 'none' (default: the student's, with "
                   "which its threshold was calibrated).")
@click.option("--force", is_flag=True, help="Redo keyframes already predicted.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Run directory (bev/<sample>.npz).")
@dataroot_option
def predict(model, scene, classes, text_model, device, threshold, group_threshold, tta, exclusive, force, out,
            dataroot):
    """Predict BEV rasters of SCENE with a distilled student (camera images only); score with `ovrecon evaluate`."""
    from ovrecon.dataset import open_dataset
    from ovrecon.distill.predict import predict_scene
    from ovrecon.paths import check_output_root

    dataset = open_dataset(dataroot)
    scene = scene or dataset.default_scene()
    out = check_output_root(out, dataroot)
    summary = predict_scene(model, dataset.scene(scene), out, classes=classes, text_model=text_model, device=device,
                            threshold=threshold, group_threshold=group_threshold, tta=tta, exclusive=exclusive, force=force, command=" ".join(["ovrecon", *sys.argv[1:]]), dataroot=dataroot)
    click.echo(json.dumps(summary))
