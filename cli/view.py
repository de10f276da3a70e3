"""``ovrecon view RUN|RECON``: a browser viewer (viser) of one scene: LiDAR, boxes, BEV raster, cameras, Gaussians."""

from __future__ import annotations

import time
from pathlib import Path

import click


@click.command("view")
@click.argument("path", metavar="RUN|RECON", type=click.Path(path_type=Path))
@click.option("--port", type=click.IntRange(0, 65535), default=8080, show_default=True,
              help="Port to serve on (the next free one when taken; 0: any free port).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to bind; only this machine can connect unless you name another (0.0.0.0: every interface).")
@click.option("--gt", "gt", type=click.Path(exists=True, path_type=Path), default=None,
              help="Dataset holding the scene (default: the run's dataroot from its manifest).")
@click.option("--recon", type=click.Path(path_type=Path), default=None,
              help="A reconstruction of the scene to show (default: RUN/recon when it exists).")
@click.option("--language", default=None, metavar="TEXT",
              help="Colour the Gaussians of a Lang-BAGS reconstruction by the relevancy of TEXT.")
@click.option("--text-model", default=None, help="Text encoder folder for --language (default: the labels' CLIP model).")
@click.option("--max-points", type=click.IntRange(1000), default=400_000, show_default=True,
              help="LiDAR points sent to the browser, all keyframes and sweeps together.")
def view(path, port, host, gt, recon, language, text_model, max_points):
    """Serve a viewer of RUN (a label/propose/predict run, with RUN/recon when reconstructed) or RECON.

    Everything is read before the server starts; it prints its URL and runs until Ctrl-C.
    """
    from ovrecon.viz.viewer import serve

    if not host.strip():
        raise click.BadParameter("empty host", param_hint="--host")
    viewer, timings = serve(path, host=host, port=port, gt=gt, recon=recon, language=language,
                            text_model=text_model, max_points=max_points)
    try:
        if host not in ("127.0.0.1", "localhost", "::1"):
            click.echo(f"warning: bound to {host}: other machines on the network can open this viewer", err=True)
        click.echo(f"ovrecon view: {viewer.url}  ({viewer.scene.name}, {len(viewer.scene.keyframes)} keyframe(s), "
                   f"ready in {timings['load_s'] + timings['serve_s']:.1f} s; Ctrl-C to stop)", err=False)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        click.echo("stopped", err=True)
    finally:
        viewer.stop()
