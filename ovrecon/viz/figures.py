"""Figures of labeled keyframes: the six cameras in their rig positions and a BEV panel, drawn from a run.

One module for `ovrecon show`, evaluate's report and the notebooks. It reads run directories
through the public readers (`ovrecon.labels`, `ovrecon.proposals.model`, `ovrecon.bev.export`)
and places everything with `ovrecon.geometry` alone, so a figure can be checked against the
geometry: `Figure.panels` says where each panel lies and maps camera pixels, ego points and BEV
cells onto the canvas.

Convention:
    - Layout (as the devkit's ``render_sample``): cameras FRONT_LEFT, FRONT, FRONT_RIGHT on the
      first row and BACK_LEFT, BACK, BACK_RIGHT on the second (other channels follow, three a
      row); the BEV panel to their right, forward (+x) up and left (+y) to the left, as the BEV
      grid's rows and columns. A reconstruction adds its rendered views below the real ones and
      its BEV occupancy below the BEV panel; a raster run (``ovrecon predict``) shows the
      student's BEV beside the GT's.
    - Colours follow evaluate's class-agnostic box matching (`ovrecon.evaluate.box_outcomes`,
      key "object", BEV IoU >= 0.3 within 50 m, >= 10 LiDAR points): a pseudo box is green
      (true positive), red (false positive) or grey (ignored / out of range); a GT box blue
      (matched) or orange (missed), grey when it does not count. Without GT, pseudo boxes take
      their class colour (`ovrecon.bev.export.class_colour`).
    - In the BEV panel pseudo footprints and missed GT footprints are filled, blended at
      `FILL_ALPHA` over the LiDAR layer (points coloured by height, -2 m to 4 m on OpenCV's
      turbo map); matched and ignored GT footprints are outlined. In the cameras, masks are
      blended in the box's class colour, pseudo boxes drawn 2 px with "class score", GT 1 px.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, InvalidValueError, OvreconError, RunDirectoryError, SceneNotFoundError
from ovrecon.geometry import BEVGrid
from ovrecon.geometry.box import BOX_EDGES
from ovrecon.geometry.camera import NEAR_PLANE, Camera

log = logging.getLogger(__name__)

RIG_LAYOUT = (("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"), ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"))
# RGB. Pseudo boxes by their outcome, GT boxes by theirs (`ovrecon.evaluate.BoxOutcomes`).
PSEUDO_COLOURS = {"tp": (0, 170, 60), "fp": (230, 30, 30), "ignored": (150, 150, 150), "excluded": (150, 150, 150)}
GT_COLOURS = {"tp": (30, 110, 255), "missed": (255, 140, 0), "ignored": (170, 170, 170)}
FILL_ALPHA = 0.5  # footprint fills in the BEV panel
MASK_ALPHA = 0.45  # masks in the cameras
HEIGHT_RANGE = (-2.0, 4.0)  # metres (ego z) spanned by the LiDAR height colours
TITLE_H, LEGEND_H, GAP = 30, 28, 4
BACKGROUND = (255, 255, 255)
_FONT_SCALE = 0.45


# Data of one keyframe ------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class KeyframeData:
    """What a figure of one keyframe shows (read from a run by `RunView.keyframe`).

    Attributes:
        sample: the dataset's `Sample` (cameras, LiDAR, annotations).
        predictions: the run's boxes as `ovrecon.evaluate.EvalBox` (label None for proposals).
        gt: the GT boxes as EvalBox, empty where the dataset has none.
        outcomes: evaluate's matching of predictions and GT, or None without GT (or for a raster run).
        masks: channel -> [H, W] uint16 instance ids (k + 1 = predictions[k], 0 background).
        raster: the predicted BEVRaster of a raster run (``ovrecon predict``), else None.
        renders: channel -> path of the reconstruction's rendered colour of this keyframe.
        bev_occupancy: path of the reconstruction's BEV occupancy render of this keyframe, or None.
        mode: "boxes", "proposals" or "raster".
    """

    sample: object
    predictions: tuple = ()
    gt: tuple = ()
    outcomes: object = None
    masks: dict = field(default_factory=dict)
    raster: object = None
    renders: dict = field(default_factory=dict)
    bev_occupancy: Path | None = None
    mode: str = "boxes"

    @property
    def has_gt(self) -> bool:
        return bool(self.sample.has_annotations)


def keyframe_data(sample, boxes=(), masks: dict | None = None, mode: str = "boxes", raster=None) -> KeyframeData:
    """Return the `KeyframeData` of a sample and its boxes (LabeledBox, Proposal or EvalBox), matched against its GT.

    `masks` maps camera channels to instance ids (k + 1 = boxes[k]), as ``LabelResult.masks``;
    this is how a notebook draws a keyframe it labeled in memory, without a run directory.
    """
    from ovrecon.evaluate import EvalBox, SampleEval, box_outcomes

    predictions = tuple(b if isinstance(b, EvalBox) else
                        EvalBox(b.box, getattr(b, "label", None), float(getattr(b, "score", 1.0)),
                                int(getattr(b, "visibility", 0)), int(getattr(b, "num_points", -1))) for b in boxes)
    gt = ()
    if sample.has_annotations:
        gt = tuple(EvalBox(a.box, a.detection_class, 1.0, a.visibility, a.num_lidar_pts) for a in sample.annotations)
    outcomes = None
    if sample.has_annotations and raster is None:
        outcomes = box_outcomes(SampleEval(sample.token, gt, predictions), "object")
    return KeyframeData(sample, predictions, gt, outcomes, dict(masks or {}), raster, mode=mode)


def _run_mode(run) -> tuple[str, list[str]]:
    for mode, stage in (("boxes", "boxes"), ("proposals", "proposals"), ("raster", "bev")):
        tokens = run.samples_done(stage)
        if tokens:
            return mode, tokens
    return "", []


class RunView:
    """A run directory (and its reconstruction, if any) opened for drawing.

    `path` is an `ovrecon label`/`propose`/`predict` run directory, or a reconstruction folder
    (``gaussians.ply``, ``renders/``) whose parent is the labels run (``RUN/recon``). `gt` is
    the dataset holding the scene (default: the run's dataroot); `scene` may be given instead.
    """

    def __init__(self, path: str | os.PathLike, gt: str | os.PathLike | None = None, recon=None, scene=None):
        from ovrecon.run import RunDirectory

        path = Path(path)
        if not path.is_dir():
            raise RunDirectoryError(f"{path}: no such run directory")
        if not (path / "manifest.json").is_file() and is_reconstruction(path):
            recon, path = path if recon is None else recon, path.parent
            if not (path / "manifest.json").is_file():
                raise RunDirectoryError(f"{recon}: a reconstruction, but its parent {path} is no labels run "
                                        "(no manifest.json); pass the labels run")
        if not (path / "manifest.json").is_file():
            raise RunDirectoryError(f"{path}: not an ovrecon run directory (no manifest.json) nor a "
                                    "reconstruction (no gaussians.ply)")
        self.run = RunDirectory(path)
        self.manifest = self.run.read_manifest()
        if recon is None and is_reconstruction(path / "recon"):
            recon = path / "recon"
        self.recon = Path(recon) if recon is not None else None
        self.mode, tokens = _run_mode(self.run)
        if not tokens:
            raise RunDirectoryError(f"{path}: no boxes/, proposals/ or bev/ to draw")
        if scene is None:
            from ovrecon.dataset import open_dataset

            name, root = self.manifest.get("scene"), gt or self.manifest.get("dataroot")
            if not name or not root:
                raise RunDirectoryError(f"{path}: manifest names no scene/dataroot; pass --gt DATAROOT")
            scene = open_dataset(root).scene(name)
        self.scene = scene
        done = set(tokens)
        self.samples = [s for s in scene.samples if s.token in done]
        if not self.samples:
            raise RunDirectoryError(f"{path}: none of its keyframes belong to scene {scene.name}")

    def select(self, keys: Sequence[str] = ()) -> list:
        """Return the run's samples named by `keys` (tokens or keyframe indices in the scene); all when empty."""
        if not keys:
            return list(self.samples)
        by_token = {s.token: s for s in self.samples}
        picked = []
        for key in keys:
            key = str(key).strip()
            if key in by_token:
                picked.append(by_token[key])
            elif key.isdigit() and int(key) < len(self.scene.samples) and self.scene.samples[int(key)].token in by_token:
                picked.append(by_token[self.scene.samples[int(key)].token])
            else:
                raise SceneNotFoundError(f"{self.run.root}: no keyframe '{key}' in this run (tokens, or indices "
                                         f"0..{len(self.scene.samples) - 1} of those it holds)")
        return picked

    def keyframe(self, sample) -> KeyframeData:
        """Return the `KeyframeData` of one of the run's samples."""
        from ovrecon.paths import safe_name

        token = sample.token
        boxes, raster, masks = [], None, {}
        if self.mode == "boxes":
            from ovrecon.labels import read_labeled_boxes

            _, boxes = read_labeled_boxes(self.run.boxes_path(token))
            masks = self._masks(sample)
        elif self.mode == "proposals":
            from ovrecon.proposals.model import read_proposals

            boxes = read_proposals(self.run.proposal_path(token)).proposals
        else:
            from ovrecon.bev.export import read_bev_npz

            raster = read_bev_npz(self.run.bev_path(token))
        data = keyframe_data(sample, boxes, masks, self.mode, raster)
        renders, occupancy = {}, None
        if self.recon is not None and (self.recon / "renders").is_dir():
            folder = self.recon / "renders"
            for channel in sample.cameras:
                path = folder / f"{safe_name(f'{token}_{channel}', 'render name')}_colour.png"
                if path.is_file():
                    renders[channel] = path
            path = folder / f"{safe_name(token, 'sample token')}_bev_occupancy.png"
            occupancy = path if path.is_file() else None
        return dataclasses.replace(data, renders=renders, bev_occupancy=occupancy)

    def _masks(self, sample) -> dict:
        from ovrecon.images import read_image
        from ovrecon.paths import safe_name

        folder = self.run.root / "masks" / safe_name(sample.token, "sample token")
        out = {}
        for channel in sample.cameras:
            path = folder / f"{safe_name(channel, 'camera channel')}.png"
            if path.is_file():
                ids = read_image(path, what="mask")
                if ids.ndim != 2:
                    raise CorruptFileError(path, f"a mask must be one channel of instance ids, got shape {ids.shape}")
                out[channel] = ids
        return out


def is_reconstruction(path: Path) -> bool:
    """Return whether `path` is an `ovrecon reconstruct` output folder (gaussians.ply or renders/)."""
    return path.is_dir() and ((path / "gaussians.ply").is_file() or (path / "renders").is_dir())


# The figure ----------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Panel:
    """A rectangle of the figure's canvas: a camera view (with the camera scaled to it) or a BEV map."""

    name: str
    x: int
    y: int
    width: int
    height: int
    camera: Camera | None = None
    grid: BEVGrid | None = None

    def pixel_to_canvas(self, uv: np.ndarray) -> np.ndarray:
        """Return canvas (x, y) [N, 2] of pixel coordinates [N, 2] of this panel's camera (or panel pixels)."""
        return np.asarray(uv, float) + (self.x, self.y)

    def ego_to_panel(self, xy: np.ndarray) -> np.ndarray:
        """Return panel pixel coordinates [N, 2] (x right, y down) of ego points xy [N, 2] in a BEV panel."""
        if self.grid is None:
            raise InvalidValueError(f"panel {self.name}: not a BEV panel")
        xy = np.asarray(xy, float).reshape(-1, 2)
        rows, cols = self.grid.xy_to_cell(xy[:, 0], xy[:, 1])
        scale = self.width / self.grid.size
        return np.stack([(cols + 0.5) * scale, (rows + 0.5) * scale], -1)

    def ego_to_canvas(self, xy: np.ndarray) -> np.ndarray:
        """Return canvas (x, y) [N, 2] of ego points xy [N, 2] in a BEV panel."""
        return self.ego_to_panel(xy) + (self.x, self.y)

    def cell_to_canvas(self, row: int, col: int) -> tuple[int, int]:
        """Return the canvas pixel (x, y) at the centre of BEV cell (row, col)."""
        scale = self.width / self.grid.size
        return int(self.x + (col + 0.5) * scale), int(self.y + (row + 0.5) * scale)


@dataclass(frozen=True, eq=False)
class Figure:
    """A drawn keyframe: the RGB canvas [H, W, 3] uint8 and its panels by name.

    ``bev_under`` is the main BEV panel as it was before the footprints were blended over it
    (the LiDAR layer), so a footprint cell's colour can be predicted exactly:
    ``(1 - FILL_ALPHA) * under + FILL_ALPHA * colour``.
    """

    image: np.ndarray
    panels: dict
    bev_under: np.ndarray | None = None

    def write(self, path: str | os.PathLike) -> Path:
        """Atomically write the figure as PNG; return the path."""
        import cv2

        from ovrecon.atomic import write_bytes

        ok, data = cv2.imencode(".png", self.image[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise CorruptFileError(path, "PNG encoding failed")
        write_bytes(path, data.tobytes())
        return Path(path)


def camera_rows(channels: Sequence[str]) -> list[list[str | None]]:
    """Return the rig layout of `channels`: the nuScenes rows (where present), then the others three a row."""
    present = set(channels)
    rows = [[c if c in present else None for c in row] for row in RIG_LAYOUT if present & set(row)]
    rest = [c for c in channels if not any(c in row for row in RIG_LAYOUT)]
    rows += [rest[i:i + 3] + [None] * (3 - len(rest[i:i + 3])) for i in range(0, len(rest), 3)]
    return rows


def draw_keyframe(data: KeyframeData, tile_width: int = 480, lidar_sweeps: int = 1, title: str | None = None) -> Figure:
    """Return the `Figure` of one keyframe (layout and colours: the module's Convention).

    Args:
        data: the keyframe (`RunView.keyframe`).
        tile_width: width of each camera tile in pixels (the height follows the first camera's aspect).
        lidar_sweeps: LiDAR sweeps aggregated into the BEV panel (1 = the keyframe's own).
        title: the title line (default: scene, keyframe index, token, mode and the matching counts).
    """
    import cv2  # noqa: F401  (fail early with ImportError when OpenCV is missing)

    if not 64 <= int(tile_width) <= 4096:
        raise InvalidValueError(f"tile_width: must be in [64, 4096], got {tile_width}")
    sample = data.sample
    channels = list(sample.cameras)
    rows = camera_rows(channels)
    tile_w = int(tile_width)
    if channels:
        cam0 = sample.camera(channels[0])
        tile_h = max(16, int(round(tile_w * cam0.height / cam0.width)))
    else:
        tile_h = tile_w * 9 // 16
    n_rows = max(len(rows), 2)
    real_h = n_rows * tile_h + (n_rows - 1) * GAP
    render_rows = bool(data.renders)
    cams_w = 3 * tile_w + 2 * GAP if channels else 0
    bev_side = real_h
    n_bev = 2 if data.raster is not None else 1
    width = cams_w + n_bev * (bev_side + GAP) + (GAP if not channels else 0)
    height = TITLE_H + real_h + (GAP + real_h if render_rows or data.bev_occupancy is not None else 0) + LEGEND_H
    canvas = np.full((height, width, 3), BACKGROUND, np.uint8)
    panels: dict[str, Panel] = {}
    grid = data.raster.grid if data.raster is not None else BEVGrid()

    pred_colours, gt_colours = _box_colours(data)
    for r, row in enumerate(rows):
        for c, channel in enumerate(row):
            if channel is None:
                continue
            x, y = c * (tile_w + GAP), TITLE_H + r * (tile_h + GAP)
            cam = sample.camera(channel).scaled(tile_w, tile_h)
            tile, found = _camera_tile(data, channel, cam, pred_colours, gt_colours)
            canvas[y:y + tile_h, x:x + tile_w] = tile
            panels[channel] = Panel(channel, x, y, tile_w, tile_h, camera=cam)
            _caption(canvas, channel if found else f"{channel}: image file missing", x, y)
            if render_rows:
                ry = y + real_h + GAP
                rpanel = Panel(f"render:{channel}", x, ry, tile_w, tile_h, camera=cam)
                panels[rpanel.name] = rpanel
                if channel in data.renders:
                    render = _read_rgb(data.renders[channel], tile_w, tile_h)
                    _draw_boxes_on(render, Panel(channel, 0, 0, tile_w, tile_h, camera=cam), data, pred_colours,
                                   gt_colours, labels=False)
                    canvas[ry:ry + tile_h, x:x + tile_w] = render
                else:
                    canvas[ry:ry + tile_h, x:x + tile_w] = 235
                _caption(canvas, f"BAGS render {channel}" if channel in data.renders else f"{channel}: not rendered",
                         x, ry)

    bx = cams_w + (GAP if channels else GAP)
    bev = Panel("bev", bx, TITLE_H, bev_side, bev_side, grid=grid)
    panels["bev"] = bev
    lidar, lidar_note = load_lidar_or_none(sample, lidar_sweeps), ""
    if lidar is None:
        lidar, lidar_note = np.zeros((0, 3)), " (no LiDAR file)"
    under = _bev_lidar(bev, lidar)
    if data.raster is not None:
        under = _blend_raster(under, data.raster, bev)
    tile = under.copy()
    _bev_footprints(tile, bev, data, pred_colours, gt_colours)
    canvas[bev.y:bev.y + bev_side, bev.x:bev.x + bev_side] = tile
    _caption(canvas, ("BEV: student" if data.raster is not None else "BEV: LiDAR, pseudo and GT footprints") + lidar_note,
             bev.x, bev.y)
    if data.raster is not None:
        from ovrecon.bev.rasterize import rasterize_annotations

        gpanel = Panel("bev:gt", bx + bev_side + GAP, TITLE_H, bev_side, bev_side, grid=grid)
        panels["bev:gt"] = gpanel
        gt_tile = _bev_lidar(gpanel, lidar)
        if data.has_gt:
            gt_tile = _blend_raster(gt_tile, rasterize_annotations(sample.annotations, data.raster.classes, grid), gpanel)
        _bev_footprints(gt_tile, gpanel, data, pred_colours, gt_colours)
        canvas[gpanel.y:gpanel.y + bev_side, gpanel.x:gpanel.x + bev_side] = gt_tile
        _caption(canvas, "BEV: ground truth" if data.has_gt else "BEV: no ground truth", gpanel.x, gpanel.y)
    if data.bev_occupancy is not None:
        import cv2

        opanel = Panel("bev:occupancy", bx, TITLE_H + real_h + GAP, bev_side, bev_side, grid=grid)
        panels[opanel.name] = opanel
        occ = _read_rgb(data.bev_occupancy, bev_side, bev_side, cv2.INTER_NEAREST)
        canvas[opanel.y:opanel.y + bev_side, opanel.x:opanel.x + bev_side] = occ
        _caption(canvas, "BAGS BEV occupancy (green: BEV mask)", opanel.x, opanel.y)
    _title(canvas, title if title is not None else _default_title(data))
    _legend(canvas, data)
    return Figure(canvas, panels, under)


def _box_colours(data: KeyframeData) -> tuple[list, list]:
    """Return the RGB colour of each prediction and each GT box (the module's Convention)."""
    from ovrecon.bev.export import class_colour

    if data.outcomes is not None:
        pred = [PSEUDO_COLOURS[o] for o in data.outcomes.predictions]
        gt = [GT_COLOURS[o] for o in data.outcomes.gt]
    else:
        pred = [class_colour(p.label or "object") for p in data.predictions]
        gt = [GT_COLOURS["tp"]] * len(data.gt)
    return pred, gt


def _read_rgb(path: Path, width: int, height: int, interpolation=None) -> np.ndarray:
    """Return an image file as RGB [height, width, 3] uint8 (JPEGs decoded at a reduced size where that suffices)."""
    import cv2

    from ovrecon.images import image_size

    w, h = image_size(path)
    flag = cv2.IMREAD_COLOR
    for factor, reduced in ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4),
                            (2, cv2.IMREAD_REDUCED_COLOR_2)):
        if w // factor >= width and h // factor >= height:
            flag = reduced
            break
    image = cv2.imread(os.fspath(path), flag)
    if image is None:
        raise CorruptFileError(path, "unreadable image")
    if image.shape[:2] != (height, width):
        interp = interpolation if interpolation is not None else (
            cv2.INTER_AREA if image.shape[1] > width else cv2.INTER_LINEAR)
        image = cv2.resize(image, (width, height), interpolation=interp)
    return np.ascontiguousarray(image[..., ::-1])


def load_lidar_or_none(sample, sweeps: int = 1):
    """Return the sample's LiDAR points [N, 3] (ego frame, `sweeps` aggregated), or None when its file is missing
    (a keyframe of a partial dataset, as a camera-only keyframe of mmdet3d v0.x infos)."""
    from ovrecon.errors import MissingFileError

    try:
        return sample.load_lidar(max(1, int(sweeps))).xyz
    except MissingFileError as exc:
        log.warning("keyframe %s: %s; drawn without LiDAR", sample.token, exc)
        return None


def _camera_tile(data: KeyframeData, channel: str, cam: Camera, pred_colours, gt_colours) -> tuple[np.ndarray, bool]:
    """Return one camera's tile (the image, the masks blended, GT and pseudo boxes with their labels) and whether
    the image file was there (a missing one leaves a grey tile with the boxes still projected)."""
    import cv2

    from ovrecon.bev.export import class_colour

    path = data.sample.cameras[channel].path
    found = Path(path).is_file()
    tile = _read_rgb(path, cam.width, cam.height) if found else np.full((cam.height, cam.width, 3), 200, np.uint8)
    ids = data.masks.get(channel)
    if ids is not None and len(data.predictions) and ids.any():
        if ids.shape != tile.shape[:2]:
            ids = cv2.resize(ids, (cam.width, cam.height), interpolation=cv2.INTER_NEAREST)
        lut = np.zeros((max(int(ids.max()), len(data.predictions)) + 1, 3), np.float32)
        for k, p in enumerate(data.predictions):
            lut[k + 1] = class_colour(p.label or "object")
        on = (ids > 0) & (ids <= len(data.predictions))
        blended = tile[on].astype(np.float32) * (1 - MASK_ALPHA) + lut[ids[on]] * MASK_ALPHA
        tile[on] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)
    panel = Panel(channel, 0, 0, cam.width, cam.height, camera=cam)
    _draw_boxes_on(tile, panel, data, pred_colours, gt_colours, labels=True)
    return tile, found


def box_edges_pixels(camera: Camera, box, near: float = NEAR_PLANE) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return the box's edges in the camera's pixels, each clipped at the near plane: [(uv_a [2], uv_b [2]), ...]."""
    return _edges_from_cam(camera.T_cam_ego.apply(box.corners()), camera.K, near)


def _edges_from_cam(corners_cam: np.ndarray, K: np.ndarray, near: float = NEAR_PLANE) -> list:
    segments = []
    for a, b in BOX_EDGES:
        pa, pb = corners_cam[a], corners_cam[b]
        if pa[2] < near and pb[2] < near:
            continue
        if pa[2] < near or pb[2] < near:
            t = (near - pa[2]) / (pb[2] - pa[2])
            clipped = pa + t * (pb - pa)
            pa, pb = (clipped, pb) if pa[2] < near else (pa, clipped)
        uv = np.stack([pa, pb]) @ K.T
        segments.append((uv[0, :2] / uv[0, 2], uv[1, :2] / uv[1, 2]))
    return segments


def _draw_boxes_on(canvas: np.ndarray, panel: Panel, data: KeyframeData, pred_colours, gt_colours, labels: bool):
    """Draw GT (1 px) then pseudo boxes (2 px, "class score" above) of the keyframe into a camera panel."""
    import cv2

    cam = panel.camera
    T = cam.T_cam_ego.matrix
    limit = 1e5
    for boxes, colours, thickness in ((data.gt, gt_colours, 1), (data.predictions, pred_colours, 2)):
        if not boxes:
            continue
        corners = np.stack([b.box.corners() for b in boxes]) @ T[:3, :3].T + T[:3, 3]  # [B, 8, 3] camera frame
        for k in np.flatnonzero((corners[:, :, 2] >= NEAR_PLANE).any(1)):
            segments = _edges_from_cam(corners[k], cam.K)
            ends = np.array(segments).reshape(-1, 2)
            (u0, v0), (u1, v1) = ends.min(0), ends.max(0)
            if u1 < 0 or v1 < 0 or u0 >= cam.width or v0 >= cam.height:
                continue
            colour = tuple(int(v) for v in colours[k])
            for ua, ub in segments:
                pa = np.clip(panel.pixel_to_canvas(ua[None])[0], -limit, limit)
                pb = np.clip(panel.pixel_to_canvas(ub[None])[0], -limit, limit)
                cv2.line(canvas, tuple(int(round(v * 16)) for v in pa), tuple(int(round(v * 16)) for v in pb),
                         colour, thickness, cv2.LINE_8, 4)  # shift 4: endpoints in 1/16 px
            if labels and thickness == 2:
                b = boxes[k]
                x = int(np.clip(panel.x + max(u0, 0), panel.x, panel.x + panel.width - 60))
                y = int(np.clip(panel.y + max(v0, 0) - 3, panel.y + 12, panel.y + panel.height - 2))
                _text(canvas, f"{b.label or 'object'} {b.score:.2f}", x, y, colour)


def _bev_lidar(panel: Panel, xyz: np.ndarray) -> np.ndarray:
    """Return a BEV panel's base layer [S, S, 3]: white, 10 m grid lines, LiDAR points coloured by height, the ego."""
    import cv2

    side = panel.width
    tile = np.full((side, side, 3), BACKGROUND, np.uint8)
    grid = panel.grid
    for metres in np.arange(-grid.half_extent, grid.half_extent + 1e-6, 10.0):
        p = panel.ego_to_panel(np.array([[metres, 0.0], [0.0, metres]]))
        tile[int(np.clip(p[0, 1], 0, side - 1)), :] = (232, 232, 232)
        tile[:, int(np.clip(p[1, 0], 0, side - 1))] = (232, 232, 232)
    if len(xyz):
        order = np.argsort(xyz[:, 2], kind="stable")  # higher points last: structures stay visible
        pts = xyz[order]
        px = panel.ego_to_panel(pts[:, :2])
        cols, rows = np.floor(px[:, 0]).astype(np.int64), np.floor(px[:, 1]).astype(np.int64)
        keep = (cols >= 0) & (cols < side) & (rows >= 0) & (rows < side)
        lo, hi = HEIGHT_RANGE
        level = np.clip((pts[keep, 2] - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
        colours = cv2.applyColorMap(level[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]
        tile[rows[keep], cols[keep]] = colours
    ego = panel.ego_to_panel(np.array([[2.25, 0.0], [-2.25, 1.0], [-2.25, -1.0]]))
    cv2.fillPoly(tile, [np.round(ego * 16).astype(np.int32)], (0, 0, 0), cv2.LINE_8, 4)
    return tile


def _blend_raster(tile: np.ndarray, raster, panel: Panel) -> np.ndarray:
    """Return the tile with a raster's classes painted (class colours, later channels on top), cells scaled to the panel."""
    import cv2

    from ovrecon.bev.export import class_colour

    H, W = raster.grid.shape
    rgb = np.zeros((H, W, 3), np.uint8)
    covered = np.zeros((H, W), bool)
    for c, name in enumerate(raster.classes):
        on = raster.labels[c] > 0
        rgb[on] = class_colour(name)
        covered |= on
    side = panel.width
    rgb = cv2.resize(rgb, (side, side), interpolation=cv2.INTER_NEAREST)
    covered = cv2.resize(covered.astype(np.uint8), (side, side), interpolation=cv2.INTER_NEAREST) > 0
    out = tile.copy()
    out[covered] = (0.35 * tile[covered] + 0.65 * rgb[covered] + 0.5).astype(np.uint8)
    return out


def _bev_footprints(tile: np.ndarray, panel: Panel, data: KeyframeData, pred_colours, gt_colours) -> None:
    """Blend the filled footprints (missed GT, then pseudo) at FILL_ALPHA, then outline GT (2 px) and pseudo (1 px)."""
    import cv2

    from ovrecon.bev.rasterize import footprints

    def polygons(boxes):
        fps = footprints([b.box for b in boxes]) if boxes else np.zeros((0, 4, 2))
        return [np.round(panel.ego_to_panel(fp) * 16).astype(np.int32) for fp in fps]

    gt_poly, pred_poly = polygons(data.gt), polygons(data.predictions)
    gt_out = data.outcomes.gt if data.outcomes is not None else ("tp",) * len(data.gt)
    fills = [(gt_poly[k], gt_colours[k]) for k in range(len(gt_poly)) if gt_out[k] == "missed"]
    fills += [(pred_poly[k], pred_colours[k]) for k in range(len(pred_poly))]
    by_colour: dict[tuple, list] = {}
    for poly, colour in fills:  # one mask per colour, so overlapping footprints of a colour blend once
        by_colour.setdefault(tuple(int(v) for v in colour), []).append(poly)
    mask = np.zeros(tile.shape[:2], np.uint8)
    for colour, polys in by_colour.items():
        mask[:] = 0
        cv2.fillPoly(mask, polys, 1, cv2.LINE_8, 4)
        on = mask > 0
        tile[on] = ((1 - FILL_ALPHA) * tile[on] + FILL_ALPHA * np.array(colour, float) + 0.5).astype(np.uint8)
    for polys, colours, thickness in ((gt_poly, gt_colours, 2), (pred_poly, pred_colours, 1)):
        for poly, colour in zip(polys, colours):
            cv2.polylines(tile, [poly], True, tuple(int(v) for v in colour), thickness, cv2.LINE_8, 4)


def _text(canvas, text: str, x: int, y: int, colour=(0, 0, 0), background=True) -> None:
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    (w, h), base = cv2.getTextSize(text, font, _FONT_SCALE, 1)
    if background:
        x0, y0 = max(0, x - 1), max(0, y - h - 2)
        region = canvas[y0:y + base, x0:x + w + 1]
        region[:] = (region * 0.35 + 255 * 0.65).astype(np.uint8)
    cv2.putText(canvas, text, (x, y), font, _FONT_SCALE, tuple(int(v) for v in colour), 1, cv2.LINE_AA)


def _caption(canvas, text: str, x: int, y: int) -> None:
    _text(canvas, text, x + 4, y + 15)


def _default_title(data: KeyframeData) -> str:
    s = data.sample
    parts = [f"{s.scene_name}  keyframe {s.index}  {s.token}", data.mode]
    if data.raster is not None:
        parts.append(f"student raster, {len(data.gt)} GT")
    elif data.outcomes is not None:
        o = data.outcomes
        parts.append(f"pseudo {len(data.predictions)} (TP {o.predictions.count('tp')}, FP {o.predictions.count('fp')})")
        parts.append(f"GT {len(data.gt)} (matched {o.gt.count('tp')}, missed {o.gt.count('missed')})")
    else:
        parts.append(f"pseudo {len(data.predictions)}, no GT")
    return "   |   ".join(parts)


def _title(canvas, text: str) -> None:
    import cv2

    cv2.putText(canvas, text, (6, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)


def _legend(canvas, data: KeyframeData) -> None:
    import cv2

    y = canvas.shape[0] - LEGEND_H + 6
    x = 6
    entries = []
    if data.outcomes is not None:
        entries = [("pseudo TP", PSEUDO_COLOURS["tp"]), ("pseudo FP", PSEUDO_COLOURS["fp"]),
                   ("GT matched", GT_COLOURS["tp"]), ("GT missed", GT_COLOURS["missed"]),
                   ("ignored / beyond 50 m", PSEUDO_COLOURS["ignored"])]
    elif data.gt:
        entries = [("GT", GT_COLOURS["tp"])]
    for name, colour in entries:
        cv2.rectangle(canvas, (x, y), (x + 14, y + 14), tuple(int(v) for v in colour), -1)
        cv2.putText(canvas, name, (x + 19, y + 12), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, (0, 0, 0), 1, cv2.LINE_AA)
        x += 26 + cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, 1)[0][0] + 10
    ramp = cv2.applyColorMap(np.linspace(0, 255, 120).astype(np.uint8)[None], cv2.COLORMAP_TURBO)[0, :, ::-1]
    x += 10
    cv2.putText(canvas, f"LiDAR height {HEIGHT_RANGE[0]:g} m", (x, y + 12), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE,
                (0, 0, 0), 1, cv2.LINE_AA)
    x += 135
    if x + 120 < canvas.shape[1]:
        canvas[y:y + 14, x:x + 120] = ramp[None]
        cv2.putText(canvas, f"{HEIGHT_RANGE[1]:g} m", (x + 125, y + 12), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE,
                    (0, 0, 0), 1, cv2.LINE_AA)


# Whole runs ---------------------------------------------------------------------------------------
def figure_name(sample) -> str:
    """Return the file name of a keyframe's figure (``<token>.png``)."""
    from ovrecon.paths import safe_name

    return f"{safe_name(sample.token, 'sample token')}.png"


def write_show(view: RunView, samples: Sequence = (), out: str | os.PathLike | None = None,
               tile_width: int = 480, lidar_sweeps: int = 1) -> list[Path]:
    """Write one PNG per keyframe (`draw_keyframe`) into `out` (default ``RUN/show``); return the paths."""
    out = Path(out) if out is not None else view.run.root / "show"
    written = []
    for sample in (samples or view.samples):
        figure = draw_keyframe(view.keyframe(sample), tile_width, lidar_sweeps)
        written.append(figure.write(out / figure_name(sample)))
    return written


# Score curves -------------------------------------------------------------------------------------
def score_curves(samples: Sequence, split: dict | None = None, max_distance: float = 50.0, min_points: int = 10,
                 iou_threshold: float = 0.3) -> dict:
    """Return precision and recall against the score threshold per class group, from evaluate's matching.

    Groups: "vehicle" (evaluate's vehicle row) and, for labeled runs, "base" and "novel" (boxes
    of the split's classes matched among themselves). Greedy matching by descending score makes
    the matches of the boxes above a threshold independent of those below it, so one matching
    per sample gives the whole curve. Returns ``{group: {"score": [...], "precision": [...],
    "recall": [...], "gt": n}}`` (descending scores; groups without predictions or GT left out).
    """
    from ovrecon.evaluate import DEFAULT_SPLIT, box_outcomes

    split = split or DEFAULT_SPLIT
    labeled = any(p.label is not None for s in samples for p in s.predictions)
    groups = {"vehicle": ("vehicle", ())}
    if labeled:
        groups.update({name: ("classes", tuple(split.get(name, ()))) for name in ("base", "novel")})
    curves = {}
    for name, (key, classes) in groups.items():
        scores, hits, n_gt = [], [], 0
        for s in samples:
            o = box_outcomes(s, key, labeled, "iou", iou_threshold, max_distance, min_points, classes)
            n_gt += sum(g in ("tp", "missed") for g in o.gt)
            for p, outcome in zip(s.predictions, o.predictions):
                if outcome in ("tp", "fp"):
                    scores.append(p.score)
                    hits.append(outcome == "tp")
        if not scores or not n_gt:
            continue
        order = np.argsort(-np.asarray(scores), kind="stable")
        tp = np.cumsum(np.asarray(hits)[order])
        count = np.arange(1, len(order) + 1)
        curves[name] = {"score": np.asarray(scores)[order].tolist(), "precision": (tp / count).tolist(),
                        "recall": (tp / n_gt).tolist(), "gt": int(n_gt)}
    return curves


def plot_score_curves(curves: dict, path: str | os.PathLike) -> Path:
    """Write a small PNG of precision and recall against the score threshold, one panel per group; return the path."""
    import io

    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure as MplFigure

    from ovrecon.atomic import write_bytes

    n = max(1, len(curves))
    fig = MplFigure(figsize=(3.0 * n, 2.5), dpi=100)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, (name, c) in zip(axes, curves.items()):
        ax.step(c["score"], c["precision"], where="post", label="precision", color="tab:blue")
        ax.step(c["score"], c["recall"], where="post", label="recall", color="tab:orange")
        ax.set_xlim(max(c["score"][0], 1e-6) * 1.02 if c["score"] else 1, min(c["score"]) * 0.98 if c["score"] else 0)
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{name} ({c['gt']} GT)", fontsize=9)
        ax.set_xlabel("score threshold", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    if not curves:
        axes[0].text(0.5, 0.5, "no matched groups", ha="center", va="center")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    write_bytes(path, buffer.getvalue())
    return Path(path)


def write_report_figures(run, scene, samples: Sequence, report: dict, worst: int = 3) -> list[str]:
    """Draw the show figures of the `worst` keyframes by vehicle IoU and the score curves into RUN/show/.

    Returns the Markdown lines that link them (for report.md), or [] when nothing was drawn.
    `samples` are evaluate's `SampleEval`s of the run (for the curves); `report` its report.
    """
    per_sample = {t: v for t, v in report.get("sample_vehicle_iou", {}).items() if v is not None}
    folder = run.root / "show"
    lines = ["## Figures", ""]
    if per_sample and worst > 0:
        view = RunView(run.root, scene=scene)
        by_token = {s.token: s for s in view.samples}
        ranked = sorted((v, t) for t, v in per_sample.items() if t in by_token)[:worst]
        if ranked:
            lines += [f"The {len(ranked)} keyframe(s) with the lowest vehicle IoU (`ovrecon show`):", "",
                      "| keyframe | token | vehicle IoU (%) | figure |", "|---|---|---|---|"]
        for value, token in ranked:
            sample = by_token[token]
            try:
                path = draw_keyframe(view.keyframe(sample)).write(folder / figure_name(sample))
            except OvreconError as exc:  # a figure is a by-product: an unreadable image must not cost the report
                log.warning("keyframe %s: no figure: %s", token, exc)
                lines.append(f"| {sample.index} | `{token}` | {100 * value:.1f} | not drawn: {exc} |")
                continue
            lines.append(f"| {sample.index} | `{token}` | {100 * value:.1f} | [{path.name}](show/{path.name}) |")
        lines.append("")
    curves = score_curves(samples, {k: tuple(v) for k, v in report.get("split", {}).items()} or None,
                          report["boxes"]["criteria"]["max_distance_m"], report["boxes"]["criteria"]["min_points"],
                          report["boxes"]["criteria"]["iou"])
    if curves:
        plot_score_curves(curves, folder / "score_curves.png")
        lines += ["Precision and recall against the score threshold (BEV IoU >= "
                  f"{report['boxes']['criteria']['iou']}):", "", "![score curves](show/score_curves.png)", ""]
    return lines if len(lines) > 2 else []
