"""The multi-scene branch of ``ovrecon label`` and ``ovrecon reconstruct`` (``--scenes ...``); not a command itself.

Kept apart from the commands' modules so their single-scene code stays untouched.
"""

from __future__ import annotations

import math

import click

EXIT_SOME_FAILED = 3


def resolve_scenes(dataset, scale: dict) -> list[str]:
    """Return the scene names that --scenes/--split select in `dataset`."""
    from ovrecon.scale.scenes import select_scenes

    return select_scenes(dataset.scene_names(), scale["scenes"], scale["split"], dataset.dataroot)


def make_engine(scale: dict, jobs: int):
    from ovrecon.scale.engine import get_engine

    return get_engine(scale["engine"], jobs=jobs, max_retries=scale["max_retries"], address=scale["address"],
                      gpus_per_worker=scale["gpus_per_worker"])


def echo_plan(dataset, names: list[str], every: int, workers: int, stages=("label",), costs_from=None,
              costs: dict | None = None, as_json: bool = False) -> None:
    """Print the plan of a dataset run (`ovrecon.scale.plan`) on stdout."""
    import json

    from ovrecon.scale.plan import measured_costs, plan_markdown, plan_run

    counts = {s.name: s.num_samples for s in dataset.scenes()}
    keyframes = [math.ceil(counts[n] / max(1, every)) for n in names]
    found = {}
    for root in costs_from or ():
        found.update(measured_costs(root))
    found.update(costs or {})
    plan = plan_run(keyframes, workers, stages, found)
    click.echo(json.dumps(plan.to_dict()) if as_json else plan_markdown(plan))


def finish(run, root) -> None:
    """Print the run's one-line result (stderr) and ROOT (stdout); exit 3 when a scene failed."""
    totals = {k: len(run.names(k)) for k in ("done", "failed")}
    skipped = sum(1 for e in run.scenes.values() if e.get("this_run") == "skipped")
    click.echo(f"{run.stage}: {totals['done']} of {len(run.scenes)} scene(s) done ({skipped} finished before), "
               f"{totals['failed']} failed, {run.seconds:.1f} s -> {root}/summary.md", err=True)
    click.echo(str(root))
    if run.failed:
        first = run.failed[0]
        click.echo(f"Error: {len(run.failed)} scene(s) failed, first {first}: {run.scenes[first]['error']}", err=True)
        raise click.exceptions.Exit(EXIT_SOME_FAILED)


def label_many(dataset, scale: dict, out, config, dry_run: bool, boxes, cluster_config, vocab_path, extra_classes,
               every: int, jobs: int, force: bool, command: str) -> None:
    """``ovrecon label --scenes ...``: label the selected scenes into OUT/<scene>/ on the chosen engine."""
    from ovrecon.paths import check_output_root
    from ovrecon.scale.stages import label_dataset
    from ovrecon.vocab import Vocabulary

    names = resolve_scenes(dataset, scale)
    if dry_run:  # an earlier (partial) run into the same ROOT measured the costs
        earlier = [out] if (out / "dataset.json").is_file() else []
        return echo_plan(dataset, names, every, jobs, ("label",), costs_from=earlier)
    Vocabulary.load(vocab_path, extra_classes=tuple(extra_classes))  # a bad class fails once, here, not per scene
    root = check_output_root(out, dataset.dataroot)
    engine = make_engine(scale, jobs)
    run = label_dataset(dataset, names, root, config, engine, boxes=boxes, cluster_config=cluster_config,
                        vocab_path=vocab_path, extra_classes=extra_classes, every=every, force=force, command=command)
    finish(run, root)


def reconstruct_many(dataset, scale: dict, labels_root, out, config, jobs: int, force: bool, command: str) -> None:
    """``ovrecon reconstruct --scenes ... --labels ROOT``: BAGS of every selected scene (ROOT/<scene>/recon/ by default)."""
    from ovrecon.paths import check_output_root
    from ovrecon.scale.stages import reconstruct_dataset

    names = resolve_scenes(dataset, scale)
    missing = [n for n in names if not (labels_root / n).is_dir()]
    if len(missing) == len(names):
        raise click.BadParameter(f"{labels_root}: holds no label run of the selected scenes "
                                 f"(no {labels_root / names[0]}/)", param_hint="--labels")
    out = None if out is None else check_output_root(out, dataset.dataroot)
    engine = make_engine(scale, jobs)
    run = reconstruct_dataset(dataset, names, labels_root, config, engine, out_root=out, force=force, command=command)
    finish(run, out if out is not None else labels_root)
