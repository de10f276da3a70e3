"""The browser viewer behind ``ovrecon view``: one scene of a run (and its reconstruction) in viser.

A thin layer over the readers `ovrecon.viz.figures` uses: everything is read and checked
before the server starts (`load_scene`), so a bad path fails with one line and no server.

Convention:
    The scene lives in one ego frame, the reference keyframe's: the reconstruction's (the first
    of ``metrics.json["keyframes"]``, where its Gaussians are) or else the run's first keyframe;
    every other keyframe's LiDAR, boxes, BEV raster and cameras are moved into it through the
    global frame (``T_ref_k = T_ref_global @ T_global_ego_k``). Scene nodes::

        /lidar/kf_<i>/sweep_<j>   points of keyframe i's sweep j (0 = the keyframe), coloured by height
        /pseudo/kf_<i>, /gt/kf_<i>   box edges (colours as in the figures) and /labels/... their labels
        /bev/kf_<i>               the BEV raster (class colours) as a ground texture at z = 0
        /cameras/kf_<i>/<CAM>     camera frusta with their images
        /gaussians, /relevancy    the BAGS Gaussians (viser splats), and with a text query their relevancy

    The keyframe slider shows keyframe i's boxes, raster and cameras; the LiDAR shows the
    current keyframe or all of them, with or without the earlier sweeps.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, InvalidValueError
from ovrecon.geometry.box import BOX_EDGES

log = logging.getLogger(__name__)

MAX_POINTS = 400_000  # LiDAR points sent to the browser, all keyframes and sweeps together
FRUSTUM_IMAGE_WIDTH = 320
BEV_TEXTURE_ALPHA = 170  # of the raster's covered cells; empty cells are transparent


@dataclass
class KeyframeScene:
    """One keyframe's part of the scene, in the reference frame."""

    index: int
    token: str
    T_ref_ego: np.ndarray  # [4, 4]
    sweeps: list = field(default_factory=list)  # [(points [N, 3] float32, colours [N, 3] uint8)], keyframe first
    pseudo: list = field(default_factory=list)  # [(corners [8, 3], rgb, text)]
    gt: list = field(default_factory=list)
    bev_rgba: np.ndarray | None = None  # [H, W, 4] uint8
    cameras: list = field(default_factory=list)  # [(name, fov_y, aspect, wxyz [4], position [3], image [h, w, 3])]


@dataclass
class ViewerScene:
    """Everything `Viewer` shows, read before any server starts."""

    name: str
    reference: str  # token of the reference keyframe
    keyframes: list
    grid_half_extent: float = 50.0
    gaussians: dict | None = None  # centers [N, 3], covariances [N, 3, 3], rgbs [N, 3], opacities [N, 1]
    relevancy: np.ndarray | None = None  # [N] in [0, 1] with a text query
    query: str | None = None


def _quats_to_matrices(wxyz: np.ndarray) -> np.ndarray:
    """Return rotation matrices [N, 3, 3] of unit quaternions [N, 4] (wxyz)."""
    q = wxyz / np.linalg.norm(wxyz, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def gaussian_splats(cloud) -> dict:
    """Return viser's splat arrays of a `GaussianCloud`: centers, covariances (R S^2 R^T), rgbs, opacities."""
    R = _quats_to_matrices(cloud.quats.astype(np.float64))
    s = np.exp(cloud.log_scales.astype(np.float64))
    cov = np.einsum("nij,nj,nkj->nik", R, s * s, R)
    opacity = 1.0 / (1.0 + np.exp(-cloud.opacity_logits.astype(np.float64)))
    return {"centers": cloud.means.astype(np.float32), "covariances": cov.astype(np.float32),
            "rgbs": np.clip(cloud.colours, 0, 1).astype(np.float32), "opacities": opacity[:, None].astype(np.float32)}


def gaussian_relevancy(recon_dir: Path, text: str, negatives=None, text_model: str | None = None) -> np.ndarray:
    """Return the LERF relevancy [N] of `text` for each Gaussian of a Lang-BAGS reconstruction (decoded latents)."""
    import torch

    from ovrecon.errors import ConfigError
    from ovrecon.lang.autoencoder import load_autoencoder
    from ovrecon.lang.query import CANONICAL_NEGATIVES, relevancy
    from ovrecon.lang.text import load_text_encoder
    from ovrecon.splat.language import LANG_FOLDER
    from ovrecon.splat.ply import read_ply

    text = str(text).strip()
    if not text:
        raise InvalidValueError("--language: the query text is empty")
    ae_path = recon_dir / LANG_FOLDER / "autoencoder.pt"
    decoder, _, extra = load_autoencoder(ae_path)
    cloud = read_ply(recon_dir / "gaussians.ply")
    if cloud.lang.shape[1] != decoder.latent_dim:
        raise CorruptFileError(recon_dir / "gaussians.ply", f"holds {cloud.lang.shape[1]} language properties, the "
                                                           f"autoencoder decodes {decoder.latent_dim}")
    source = text_model or extra.get("text_model")
    if not source:
        raise ConfigError(f"{ae_path}: no text model recorded; pass --text-model DIR")
    encoder = load_text_encoder(source)
    embedded = encoder.encode([text, *(negatives or CANONICAL_NEGATIVES)])
    with torch.no_grad():
        decoded = decoder.decode(torch.as_tensor(cloud.lang, dtype=torch.float32)).numpy()
    return relevancy(decoded, embedded[0], embedded[1:])


def _turbo(t: np.ndarray) -> np.ndarray:
    """Return RGB uint8 [N, 3] of values in [0, 1] on OpenCV's turbo map (blue -> red)."""
    import cv2

    level = np.clip(np.asarray(t, float) * 255, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(level[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1].copy()


def _height_colours(z: np.ndarray) -> np.ndarray:
    from ovrecon.viz.figures import HEIGHT_RANGE

    lo, hi = HEIGHT_RANGE
    return _turbo((np.asarray(z, float) - lo) / (hi - lo))


def _apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def load_scene(path: str | os.PathLike, gt: str | os.PathLike | None = None, language: str | None = None,
               text_model: str | None = None, max_points: int = MAX_POINTS, max_sweeps: int | None = None,
               recon: str | os.PathLike | None = None) -> ViewerScene:
    """Return the `ViewerScene` of a run directory or a reconstruction inside one (checked; nothing served yet).

    Args:
        path: a labels/proposals/predict run (RUN), or its reconstruction (RUN/recon, or any
            folder with gaussians.ply whose parent is the run).
        gt: the dataset (default: the run's dataroot).
        language: a text query: colour the Gaussians by its relevancy (a Lang-BAGS reconstruction).
        max_points: LiDAR points kept in all (every sweep subsampled alike).
        max_sweeps: sweeps per keyframe (default: all the sample holds).
        recon: the reconstruction (default: RUN/recon, or `path` itself when it is one).
    """
    import cv2

    from ovrecon.bev.export import class_colour
    from ovrecon.viz.figures import RunView, _box_colours, _read_rgb

    path = Path(path)
    if recon is not None and not Path(recon).is_dir():
        raise InvalidValueError(f"--recon {recon}: no such folder")
    view = RunView(path, gt=gt, recon=recon)
    recon = view.recon
    if language and recon is None:
        raise InvalidValueError(f"--language: {path} has no reconstruction (gaussians.ply) to query")
    reference = view.samples[0]
    if recon is not None and (recon / "metrics.json").is_file():
        import json

        try:
            tokens = json.loads((recon / "metrics.json").read_text(encoding="utf-8")).get("keyframes") or []
        except (OSError, ValueError) as exc:
            raise CorruptFileError(recon / "metrics.json", f"unreadable: {exc}") from None
        by_token = {s.token: s for s in view.scene.samples}
        if tokens and tokens[0] in by_token:
            reference = by_token[tokens[0]]
    T_ref_global = reference.T_global_ego.inverse().matrix
    keyframes = []
    sweeps_per = [1 + len(s.sweeps) if max_sweeps is None else min(max_sweeps, 1 + len(s.sweeps)) for s in view.samples]
    clouds = [_load_cloud(s, n) for s, n in zip(view.samples, sweeps_per)]
    total = sum(len(c.xyz) for c in clouds if c is not None)
    stride = max(1, int(np.ceil(total / max(1, max_points))))
    for sample, cloud in zip(view.samples, clouds):
        data = view.keyframe(sample)
        T = T_ref_global @ sample.T_global_ego.matrix
        kf = KeyframeScene(sample.index, sample.token, T)
        lags = np.zeros(0) if cloud is None else (
            np.asarray(cloud.time_lag) if cloud.time_lag is not None else np.zeros(len(cloud.xyz)))
        for lag in np.unique(lags):
            xyz = cloud.xyz[lags == lag][::stride]
            kf.sweeps.append((_apply(T, xyz).astype(np.float32), _height_colours(xyz[:, 2])))
        pred_colours, gt_colours = _box_colours(data)
        for boxes, colours, out in ((data.predictions, pred_colours, kf.pseudo), (data.gt, gt_colours, kf.gt)):
            for b, colour in zip(boxes, colours):
                text = f"{b.label or 'object'} {b.score:.2f}" if out is kf.pseudo else (b.label or "other")
                out.append((_apply(T, b.box.corners()), tuple(int(v) for v in colour), text))
        raster = data.raster
        if raster is None and view.mode == "boxes":
            from ovrecon.bev.export import read_bev_npz

            bev_path = view.run.bev_path(sample.token)
            raster = read_bev_npz(bev_path) if bev_path.is_file() else None
        if raster is not None:
            rgba = np.zeros((*raster.grid.shape, 4), np.uint8)
            for c, name in enumerate(raster.classes):
                on = raster.labels[c] > 0
                rgba[on, :3] = class_colour(name)
                rgba[on, 3] = BEV_TEXTURE_ALPHA
            kf.bev_rgba = rgba
        for channel, image in sample.cameras.items():
            if not Path(image.path).is_file():  # a partial dataset (mmdet3d v0.x LiDAR-only keyframes): frustum only
                log.warning("keyframe %s: %s image missing; its frustum is drawn empty", sample.token, channel)
            cam = image.camera
            h = max(8, int(round(FRUSTUM_IMAGE_WIDTH * cam.height / cam.width)))
            pixels = (_read_rgb(image.path, FRUSTUM_IMAGE_WIDTH, h, cv2.INTER_AREA) if Path(image.path).is_file()
                      else np.full((h, FRUSTUM_IMAGE_WIDTH, 3), 200, np.uint8))
            M = T @ cam.T_ego_cam.matrix
            from ovrecon.geometry import matrix_to_quat

            fov = 2 * np.arctan2(cam.height / 2, cam.K[1, 1])
            kf.cameras.append((channel, float(fov), cam.width / cam.height, matrix_to_quat(M[:3, :3]), M[:3, 3], pixels))
        keyframes.append(kf)
    gaussians = relevancy = None
    if recon is not None and (recon / "gaussians.ply").is_file():
        from ovrecon.splat.ply import read_ply

        gaussians = gaussian_splats(read_ply(recon / "gaussians.ply"))
        if language:
            relevancy = gaussian_relevancy(recon, language, text_model=text_model)
    return ViewerScene(view.scene.name, reference.token, keyframes, gaussians=gaussians, relevancy=relevancy,
                       query=language or None)


def _load_cloud(sample, sweeps: int):
    """Return the sample's LiDAR cloud (`sweeps` aggregated), or None when its file is missing."""
    from ovrecon.errors import MissingFileError

    try:
        return sample.load_lidar(sweeps)
    except MissingFileError as exc:
        log.warning("keyframe %s: %s; shown without LiDAR", sample.token, exc)
        return None


# viser draws an image node as a plane whose pixel columns run along the node's +x and whose rows
# run down along its +y (the mesh is turned by pi about x, as OpenCV's image axes; client
# ThreeAssets.tsx ViserImage), centred on the node. The BEV raster's row 0 is the front (+x) and
# column 0 the left (+y), so the node's +x is ego -y, its +y ego -x and its +z ego -z.
R_EGO_TEXTURE = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
BEV_TEXTURE_LIFT = 0.02  # metres above the ground, so the texture does not flicker against the grid


def bev_texture_pose(T_ref_ego: np.ndarray) -> np.ndarray:
    """Return the 4x4 pose (scene <- image node) that lays a BEV raster of keyframe ego frame on its ground."""
    T_ego_node = np.eye(4)
    T_ego_node[:3, :3] = R_EGO_TEXTURE
    T_ego_node[2, 3] = BEV_TEXTURE_LIFT
    return T_ref_ego @ T_ego_node


def texture_pixel_to_scene(T_ref_ego: np.ndarray, rows: np.ndarray, cols: np.ndarray, size: int,
                           side: float) -> np.ndarray:
    """Return scene points [N, 3] where viser shows pixel centres (rows, cols) of a size x size BEV texture."""
    px = side / size
    local = np.stack([(np.asarray(cols, float) + 0.5) * px - side / 2, (np.asarray(rows, float) + 0.5) * px - side / 2,
                      np.zeros(len(np.atleast_1d(rows)))], -1)
    return _apply(bev_texture_pose(T_ref_ego), local)


def _box_segments(boxes: list) -> tuple[np.ndarray, np.ndarray]:
    """Return line segments [B * 12, 2, 3] and their colours [B * 12, 2, 3] of (corners, rgb, text) boxes."""
    if not boxes:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    edges = np.array(BOX_EDGES)
    corners = np.stack([c for c, _, _ in boxes])  # [B, 8, 3]
    segments = corners[:, edges].reshape(-1, 2, 3)
    colours = np.repeat(np.array([rgb for _, rgb, _ in boxes], np.uint8), len(edges), 0)
    return segments.astype(np.float32), np.repeat(colours[:, None], 2, 1)


class Viewer:
    """A running viser server showing a `ViewerScene`; `stop()` ends it. ``nodes`` holds its scene handles by name."""

    def __init__(self, scene: ViewerScene, host: str = "127.0.0.1", port: int = 8080):
        import viser

        from ovrecon.geometry import matrix_to_quat

        self.scene = scene
        with contextlib.redirect_stdout(sys.stderr):  # viser's banner is a log, not data: stdout keeps our URL line
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.nodes: dict = {}
        s = self.server.scene
        s.set_up_direction("+z")
        s.add_grid("/ground_grid", width=2 * scene.grid_half_extent, height=2 * scene.grid_half_extent,
                   cell_size=10.0, plane="xy")
        for kf in scene.keyframes:
            key = f"kf_{kf.index:03d}"
            for j, (points, colours) in enumerate(kf.sweeps):
                name = f"/lidar/{key}/sweep_{j:02d}"
                self.nodes[name] = s.add_point_cloud(name, points, colours, point_size=0.08)
            for kind, boxes in (("pseudo", kf.pseudo), ("gt", kf.gt)):
                segments, colours = _box_segments(boxes)
                if len(segments):
                    name = f"/{kind}/{key}"
                    self.nodes[name] = s.add_line_segments(name, segments, colours,
                                                           thickness=2.0 if kind == "pseudo" else 1.2,
                                                           thickness_units="screen")
                for k, (corners, _, text) in enumerate(boxes):
                    name = f"/labels/{kind}/{key}/box_{k:03d}"
                    self.nodes[name] = s.add_label(name, text, position=corners[[0, 1, 4, 5]].mean(0) + (0, 0, 0.3))
            if kf.bev_rgba is not None:
                name = f"/bev/{key}"
                side = 2 * scene.grid_half_extent
                T = bev_texture_pose(kf.T_ref_ego)
                self.nodes[name] = s.add_image(name, kf.bev_rgba, side, side, format="png",
                                               wxyz=matrix_to_quat(T[:3, :3]), position=T[:3, 3])
            for channel, fov, aspect, wxyz, position, image in kf.cameras:
                name = f"/cameras/{key}/{channel}"
                self.nodes[name] = s.add_camera_frustum(name, fov, aspect, scale=1.5, image=image, format="jpeg",
                                                        wxyz=wxyz, position=position)
        if scene.gaussians is not None:
            self.nodes["/gaussians"] = s.add_gaussian_splats("/gaussians", **scene.gaussians)
            if scene.relevancy is not None:
                heat = _turbo(scene.relevancy).astype(np.float32) / 255
                splats = dict(scene.gaussians, rgbs=heat)
                self.nodes["/relevancy"] = s.add_gaussian_splats("/relevancy", **splats)
        self._gui()
        self.show_keyframe(0)
        cam = self.server.initial_camera
        cam.position = (-35.0, -35.0, 45.0)
        cam.look_at = (5.0, 0.0, 0.0)
        cam.up = (0.0, 0.0, 1.0)

    # GUI -----------------------------------------------------------------------------------
    def _gui(self) -> None:
        gui = self.server.gui
        n = len(self.scene.keyframes)
        gui.add_markdown(f"**{self.scene.name}** ({n} keyframe(s); scene frame: ego of `{self.scene.reference[:8]}`)")
        self.keyframe = gui.add_slider("keyframe", min=0, max=max(0, n - 1), step=1, initial_value=0,
                                       disabled=n <= 1)
        self.lidar_mode = gui.add_dropdown("LiDAR", ("current keyframe", "all keyframes", "none"),
                                           initial_value="current keyframe")
        self.show_sweeps = gui.add_checkbox("earlier sweeps", True)
        self.show_pseudo = gui.add_checkbox("pseudo boxes", True)
        self.show_gt = gui.add_checkbox("GT boxes", True)
        self.show_labels = gui.add_checkbox("box labels", True)
        self.show_bev = gui.add_checkbox("BEV raster", True)
        self.show_cameras = gui.add_checkbox("cameras", True)
        self.show_gaussians = gui.add_checkbox("Gaussians", self.scene.gaussians is not None,
                                               disabled=self.scene.gaussians is None)
        self.show_relevancy = None
        if self.scene.relevancy is not None:
            self.show_relevancy = gui.add_checkbox(f"relevancy: {self.scene.query}", False)
        for control in (self.keyframe, self.lidar_mode, self.show_sweeps, self.show_pseudo, self.show_gt,
                        self.show_labels, self.show_bev, self.show_cameras, self.show_gaussians,
                        *([self.show_relevancy] if self.show_relevancy else [])):
            control.on_update(lambda _event: self.show_keyframe(int(self.keyframe.value)))

    def show_keyframe(self, index: int) -> None:
        """Show keyframe `index`'s boxes, raster and cameras (and its LiDAR, per the LiDAR control)."""
        if not 0 <= index < len(self.scene.keyframes):
            raise InvalidValueError(f"keyframe: expected 0..{len(self.scene.keyframes) - 1}, got {index}")
        current = f"kf_{self.scene.keyframes[index].index:03d}"
        lidar = getattr(self, "lidar_mode", None)
        mode = lidar.value if lidar is not None else "current keyframe"
        toggles = {"pseudo": self._on("show_pseudo"), "gt": self._on("show_gt"), "bev": self._on("show_bev"),
                   "cameras": self._on("show_cameras")}
        with self.server.atomic():
            for name, handle in self.nodes.items():
                parts = name.strip("/").split("/")
                kind = parts[0]
                if kind == "lidar":
                    visible = (mode == "all keyframes" or (mode == "current keyframe" and parts[1] == current)) and (
                        parts[2] == "sweep_00" or self._on("show_sweeps"))
                elif kind == "labels":
                    visible = self._on("show_labels") and toggles[parts[1]] and parts[2] == current
                elif kind in toggles:
                    visible = toggles[kind] and parts[1] == current
                elif kind == "gaussians":
                    visible = self._on("show_gaussians") and not self._on("show_relevancy")
                elif kind == "relevancy":
                    visible = self._on("show_relevancy")
                else:
                    continue
                if handle.visible != visible:
                    handle.visible = visible

    def _on(self, name: str) -> bool:
        control = getattr(self, name, None)
        return bool(control.value) if control is not None else name != "show_relevancy"

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('', '0.0.0.0') else host}:{self.server.get_port()}/"

    def stop(self) -> None:
        """Stop the server (idempotent)."""
        server, self.server = getattr(self, "server", None), None
        if server is not None:
            with contextlib.redirect_stdout(sys.stderr):
                server.stop()


def serve(path: str | os.PathLike, host: str = "127.0.0.1", port: int = 8080, **load_options) -> tuple[Viewer, dict]:
    """Load the scene of `path` (`load_scene`), start the server; return it and the start-up timings (seconds)."""
    t0 = time.perf_counter()
    scene = load_scene(path, **load_options)
    t1 = time.perf_counter()
    viewer = Viewer(scene, host, port)
    return viewer, {"load_s": t1 - t0, "serve_s": time.perf_counter() - t1}
