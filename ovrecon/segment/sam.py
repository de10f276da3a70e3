"""Segment Anything through Hugging Face transformers: box prompts batched per image."""

from __future__ import annotations

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.segment.base import BoxPrompt, MaskResult, Segmenter, box_mask, check_image, check_prompts
from ovrecon.segment.hf import load_pretrained, resolve_device

DEFAULT_SAM_MODEL = "facebook/sam-vit-base"
_PAD_LABEL = -10  # SamPromptEncoder's label for padding points (ignored)


class SamSegmenter(Segmenter):
    """SAM masks: one image embedding per image, every box prompt of it decoded in batches.

    For each prompt the decoder returns three candidate masks (``multimask_output``); the one
    with the highest predicted IoU is kept, clipped to the prompt's box, and its predicted IoU
    (clipped to [0, 1]) is the score.

    Args:
        model: a folder written by ``save_pretrained`` or a model id in the Hugging Face cache
            (``local_files_only``; nothing is downloaded).
        device: torch device; None picks "cuda" when available.
        max_points: LiDAR point prompts per box and per kind (foreground / background), 0 = box only.
            Points are taken evenly spaced from each list, so the choice is deterministic.
        box_batch: prompts per decoder call.
        multimask: decode three candidates and keep the best (True) or a single mask.
    """

    name = "sam"

    def __init__(self, model: str = DEFAULT_SAM_MODEL, device: str | None = None, max_points: int = 0,
                 box_batch: int = 64, multimask: bool = True):
        from transformers import SamModel, SamProcessor

        if int(max_points) < 0 or int(box_batch) < 1:
            raise InvalidValueError(f"sam: max_points must be >= 0 and box_batch >= 1, got {max_points}, {box_batch}")
        self.model_source = str(model)
        self.device = resolve_device(device)
        self.max_points = int(max_points)
        self.box_batch = int(box_batch)
        self.multimask = bool(multimask)
        self.model, self.processor = load_pretrained(SamModel, SamProcessor, model, "--sam-model")
        self.model.to(self.device)

    def config(self) -> dict:
        return {"name": self.name, "model": self.model_source, "device": self.device, "max_points": self.max_points,
                "box_batch": self.box_batch, "multimask": self.multimask}

    def segment(self, image: np.ndarray, prompts: list[BoxPrompt]) -> list[MaskResult]:
        """Return one SAM `MaskResult` per prompt (full-size masks clipped to each box)."""
        import torch

        image = check_image(image)
        height, width = image.shape[:2]
        boxes = check_prompts(prompts, width, height)
        if not prompts:
            return []
        inputs = self.processor(images=image, input_boxes=[[list(b) for b in boxes]], return_tensors="pt")
        original_sizes = inputs["original_sizes"]
        reshaped_sizes = inputs["reshaped_input_sizes"]
        new_h, new_w = (float(x) for x in reshaped_sizes[0])
        point_scale = np.array([new_w / width, new_h / height])
        all_boxes = inputs["input_boxes"].to(self.device)  # [1, N, 4] in the model's input frame

        results: list[MaskResult] = []
        with torch.no_grad():
            embeddings = self.model.get_image_embeddings(inputs["pixel_values"].to(self.device))
            for start in range(0, len(prompts), self.box_batch):
                stop = min(start + self.box_batch, len(prompts))
                kwargs = {"image_embeddings": embeddings, "input_boxes": all_boxes[:, start:stop],
                          "multimask_output": self.multimask}
                points = self._point_prompts(prompts[start:stop], point_scale)
                if points is not None:
                    kwargs["input_points"] = points[0].to(self.device)
                    kwargs["input_labels"] = points[1].to(self.device)
                out = self.model(**kwargs)
                masks = self.processor.image_processor.post_process_masks(
                    out.pred_masks.cpu(), original_sizes, reshaped_sizes)[0]  # [n, K, H, W] bool
                iou = out.iou_scores[0].float().cpu().numpy()  # [n, K]
                best = iou.argmax(axis=1)
                for k in range(stop - start):
                    mask = masks[k, best[k]].numpy().astype(bool) & box_mask(boxes[start + k], width, height)
                    results.append(MaskResult(mask, float(np.clip(iou[k, best[k]], 0.0, 1.0))))
        return results

    def _point_prompts(self, prompts: list[BoxPrompt], point_scale: np.ndarray):
        """Return (points [1, n, P, 2], labels [1, n, P]) tensors, or None when no point prompts are used."""
        import torch

        if self.max_points == 0:
            return None
        chosen = []
        for prompt in prompts:
            uv, labels = [], []
            for pts, label in ((prompt.fg_points, 1), (prompt.bg_points, 0)):
                if pts is None or len(pts) == 0:
                    continue
                take = np.unique(np.linspace(0, len(pts) - 1, min(self.max_points, len(pts))).round().astype(int))
                uv.append(pts[take])
                labels.extend([label] * len(take))
            chosen.append((np.concatenate(uv) if uv else np.zeros((0, 2)), np.asarray(labels, int)))
        n_max = max(len(lab) for _, lab in chosen)
        if n_max == 0:
            return None
        points = np.zeros((1, len(prompts), n_max, 2), np.float32)
        labels = np.full((1, len(prompts), n_max), _PAD_LABEL, np.int64)
        for k, (uv, lab) in enumerate(chosen):
            points[0, k, :len(lab)] = uv * point_scale
            labels[0, k, :len(lab)] = lab
        return torch.from_numpy(points), torch.from_numpy(labels)
