"""``ovrecon query RECON "a stroller"``: open-vocabulary relevancy in a camera view and in BEV of a Lang-BAGS reconstruction."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ovrecon.cli.options import out_option


@click.command("query")
@click.argument("recon", type=click.Path(path_type=Path, file_okay=False))
@click.argument("text")
@click.option("--negatives", default=None,
              help="Comma-separated negative texts (default: LERF's canonical object,things,stuff,texture).")
@click.option("--camera", default=None, help="Camera of the reference keyframe to render (default: the first).")
@click.option("--width", type=click.IntRange(16, 4096), default=None, help="Render the camera at this width.")
@click.option("--threshold", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=0.5, show_default=True,
              help="Relevancy above which a BEV cell is in the mask (0.5: the query beats every negative).")
@click.option("--text-model", default=None,
              help="Text encoder folder (default: the CLIP model the labels were classified with).")
@out_option(help_text="Output folder for the heat maps, bev_mask.npz and query.json (default: RECON/queries/<text>).")
def query(recon, text, negatives, camera, width, threshold, text_model, out):
    """Decode the rendered language latents of RECON and score them against TEXT (LERF relevancy).

    Writes <CAM>_relevancy.png, bev_relevancy.png, bev_mask.npz (BEV cells above the threshold)
    and query.json; prints the summary as JSON.
    """
    import re

    from ovrecon.lang.query import CANONICAL_NEGATIVES, query_reconstruction
    from ovrecon.paths import inside

    if not recon.is_dir():
        raise click.BadParameter(f"{recon}: no such folder", param_hint="RECON")
    negs = CANONICAL_NEGATIVES if negatives is None else tuple(n.strip() for n in negatives.split(",") if n.strip())
    if not negs:
        raise click.BadParameter("no negative text given", param_hint="--negatives")
    if not text.strip():
        raise click.BadParameter("empty query text", param_hint="TEXT")
    if out is None:
        slug = re.sub(r"[^A-Za-z0-9]+", "_", text.strip()).strip("_")[:60] or "query"
        out = inside(recon, "queries", slug, what="query name")
    result = query_reconstruction(recon, text, negs, out, camera=camera, text_model=text_model, threshold=threshold,
                                  width=width)
    click.echo(json.dumps(result.summary()))
