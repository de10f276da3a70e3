"""Procedural nuScenes-format driving scenes with exact ground truth (`ovrecon synth`)."""

from ovrecon.synth.catalog import CLASS_SPECS, SYNTH_CLASSES
from ovrecon.synth.config import SynthConfig
from ovrecon.synth.generate import SynthSummary, generate_dataset, scene_name

__all__ = ["CLASS_SPECS", "SYNTH_CLASSES", "SynthConfig", "SynthSummary", "generate_dataset", "scene_name"]
