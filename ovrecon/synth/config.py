"""Settings of the synthetic dataset generator, as one documented dataclass."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ovrecon.config import require_known_keys
from ovrecon.errors import ConfigError
from ovrecon.synth.catalog import SYNTH_CLASSES

KEYFRAME_INTERVAL_US = 500_000  # keyframes at 2 Hz
SWEEP_INTERVAL_US = 50_000  # LiDAR at 20 Hz
MAX_SWEEPS_BETWEEN_KEYFRAMES = KEYFRAME_INTERVAL_US // SWEEP_INTERVAL_US - 1  # 9


@dataclass(frozen=True)
class SynthConfig:
    """What `generate_dataset` writes.

    Attributes:
        scenes: number of scenes, named ``synth-0001``, ``synth-0002``...
        samples: keyframes per scene (2 Hz).
        sweeps: LiDAR sweeps (20 Hz) written before each keyframe, 0..9 (9: every sweep).
        image_width, image_height: camera image size; intrinsics scale from 1600x900.
        seed: the only source of randomness; the same seed gives identical output.
        classes: object classes to populate (see `ovrecon.synth.catalog.SYNTH_CLASSES`).
        sensors: False writes only the tables (no ray casting, no files under samples/ sweeps/ gt/).
        version: name of the table folder (``v1.0-mini`` opens with the devkit's default).
        annotation_range: objects within this xy distance (m) of the ego get an annotation.
        density: scales the number of objects per 100 m of street.
        clutter: scales the street furniture (bollards, hedges, fences, shelters, kiosks) and the
            chance of a car park with rows of parked cars, a gate and a booth
            (`ovrecon.synth.furniture`); 0 gives the bare street of earlier versions.
        box_margin: metres between an object's surface and its annotation box (sides and top).
        jpeg_quality: 1..95.
        threads: Open3D ray-casting threads (0: all cores).
    """

    scenes: int = 1
    samples: int = 10
    sweeps: int = 9
    image_width: int = 1600
    image_height: int = 900
    seed: int = 0
    classes: tuple[str, ...] = field(default=SYNTH_CLASSES)
    sensors: bool = True
    version: str = "v1.0-mini"
    annotation_range: float = 60.0
    density: float = 1.0
    clutter: float = 1.0
    box_margin: float = 0.05
    jpeg_quality: int = 90
    threads: int = 0

    def __post_init__(self):
        object.__setattr__(self, "classes", tuple(self.classes))
        problems = []
        if self.scenes < 1:
            problems.append(f"scenes must be >= 1, got {self.scenes}")
        if self.samples < 1:
            problems.append(f"samples must be >= 1, got {self.samples}")
        if not 0 <= self.sweeps <= MAX_SWEEPS_BETWEEN_KEYFRAMES:
            problems.append(f"sweeps must be in 0..{MAX_SWEEPS_BETWEEN_KEYFRAMES} (20 Hz between 2 Hz keyframes), got {self.sweeps}")
        if self.image_width < 1 or self.image_height < 1:
            problems.append(f"image size must be positive, got {self.image_width}x{self.image_height}")
        unknown = [c for c in self.classes if c not in SYNTH_CLASSES]
        if unknown:
            problems.append(f"unknown class(es) {', '.join(unknown)}; choose from {', '.join(SYNTH_CLASSES)}")
        if not self.classes:
            problems.append("classes must name at least one class")
        if len(set(self.classes)) != len(self.classes):
            problems.append(f"classes repeat a name: {', '.join(self.classes)}")
        if not self.version.startswith("v1.0-"):
            problems.append(f"version must look like v1.0-<split>, got '{self.version}'")
        if not self.annotation_range > 0 or not self.density > 0:
            problems.append("annotation_range and density must be > 0")
        if not 0 <= self.clutter <= 4:
            problems.append(f"clutter must be in [0, 4], got {self.clutter}")
        if not 0.02 <= self.box_margin <= 0.3:
            problems.append(f"box_margin must be in [0.02, 0.3] m, got {self.box_margin}")
        if not 1 <= self.jpeg_quality <= 95:
            problems.append(f"jpeg_quality must be in 1..95, got {self.jpeg_quality}")
        if problems:
            raise ConfigError("SynthConfig: " + "; ".join(problems))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["classes"] = list(self.classes)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SynthConfig":
        require_known_keys(cls, d)
        return cls(**d)
