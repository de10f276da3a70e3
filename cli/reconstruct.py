"""``ovrecon reconstruct SCENE --labels RUN``: BAGS, a BEV-aware 3D Gaussian splatting of one scene (or many: --scenes)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ovrecon.cli.options import dataroot_option, out_option, scale_options


@click.command("reconstruct")
@click.argument("scene", required=False)
@click.option("--labels", "labels_dir", type=click.Path(path_type=Path, file_okay=False), required=True,
              help="An `ovrecon label` run directory of this scene (masks/, boxes/, bev/); with --scenes, "
                   "the ROOT of `ovrecon label --scenes` (ROOT/<scene>/).")
@click.option("--iters", type=click.IntRange(min=1), default=200, show_default=True, help="Optimisation steps.")
@click.option("--ratio", type=click.FloatRange(0, 1, min_open=True), default=0.1, show_default=True,
              help="Share of the scene's keyframes to use (at least one).")
@click.option("--no-bev", is_flag=True, help="Drop the BEV occupancy term (vanilla 3DGS + depth + image occupancy).")
@click.option("--depth-prior", type=click.Choice(["lidar", "mono"]), default="lidar", show_default=True)
@click.option("--mono-model", default=None, help="Local directory or cached id of a depth model (--depth-prior mono).")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--render-width", type=click.IntRange(min=16), default=160, show_default=True,
              help="Render and compare images at this width.")
@click.option("--checkpoint-every", type=click.IntRange(min=1), default=100, show_default=True,
              help="Steps between checkpoints (checkpoints/last.pt; a re-run resumes from it).")
@click.option("--sh-degree", type=click.Choice(["0", "3"]), default="3", show_default=True,
              help="SH degree of gaussians.ply: 3 = the standard 3DGS layout (45 f_rest_*, zero: BAGS fits "
                   "colours only), 0 = colours only (smaller file).")
@click.option("--language", is_flag=True,
              help="Lang-BAGS: learn a language latent per Gaussian from the run's instance embeddings "
                   "(label with --classifier clip first); adds lang_* to gaussians.ply, enables `ovrecon query`.")
@click.option("--latent-dim", type=click.IntRange(1, 256), default=3, show_default=True,
              help="Size of the language latent (--language; LangSplat's 3).")
@out_option(help_text="Output folder (default: RUN/recon; with --scenes OUT/<scene>/, default ROOT/<scene>/recon).")
@dataroot_option
@scale_options
@click.option("--jobs", type=click.IntRange(1), default=1, show_default=True, help="With --scenes: parallel scenes.")
@click.option("--force", is_flag=True, help="With --scenes: redo scenes reconstructed before.")
def reconstruct(scene, labels_dir, iters, ratio, no_bev, depth_prior, mono_model, device, render_width,
                checkpoint_every, sh_degree, language, latent_dim, out, dataroot, jobs, force, scale):
    """Optimise BAGS Gaussians of SCENE; write gaussians.ply, renders/, metrics.json and checkpoints.

    With --scenes (and --labels ROOT), every selected scene on --engine local or ray; exit code
    3 when some scenes failed (ROOT/summary.md says why).
    """
    from ovrecon.cli.options import check_scale_usage
    from ovrecon.dataset import open_dataset
    from ovrecon.errors import ConfigError
    from ovrecon.lang.autoencoder import AutoencoderConfig
    from ovrecon.paths import check_output_root
    from ovrecon.splat.reconstruct import ReconstructConfig
    from ovrecon.splat.reconstruct import reconstruct as run

    check_scale_usage(scale, scene, labels_dir)
    if scale["scenes"] is None and not scene:
        raise click.UsageError("Missing argument 'SCENE' (or --scenes for many)")
    if not labels_dir.is_dir():
        raise click.BadParameter(f"{labels_dir}: no such folder", param_hint="--labels")
    try:
        config = ReconstructConfig(iters=iters, ratio=ratio, use_bev=not no_bev, depth_prior=depth_prior,
                                   mono_model=mono_model, device=device, render_width=render_width,
                                   checkpoint_every=checkpoint_every, sh_degree=int(sh_degree), language=language,
                                   autoencoder=AutoencoderConfig(latent_dim=latent_dim))
    except ConfigError as exc:
        raise click.UsageError(str(exc)) from None
    dataset = open_dataset(dataroot)
    if scale["scenes"] is not None:
        import sys

        from ovrecon.cli.many import reconstruct_many

        return reconstruct_many(dataset, scale, labels_dir, out, config, jobs=jobs, force=force,
                                command=" ".join(["ovrecon", *sys.argv[1:]]))
    out = labels_dir / "recon" if out is None else check_output_root(out, dataroot)
    metrics = run(dataset.scene(scene), labels_dir, out, config)
    click.echo(json.dumps(metrics))
