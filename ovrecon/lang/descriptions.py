"""Varied descriptions of vehicle subclasses, generated from attribute lists: weight-free instance features.

With no CLIP weights at hand, Lang-BAGS' autoencoder can still be measured on real language
embeddings: each "instance" is a sentence describing a vehicle of a known subclass (its size,
colour, kind and surroundings), embedded with the real all-MiniLM-L6-v2, and W holds the class
prompt embeddings of the same encoder. Near subclasses (truck / trailer / construction vehicle,
bicycle / motorcycle) land close together in that space, as they do in CLIP's.

Convention:
    `vehicle_descriptions(split=...)` draws, per class, sentences from a template and a
    context phrase of that split. The "train" and "heldout" splits share no template and no
    context phrase, so every held-out sentence is a phrasing and an attribute combination never
    seen in training. Nouns (brand-free kinds of each subclass), sizes and colours are shared.
    Draws are seeded and deduplicated.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from ovrecon.errors import InvalidValueError

VEHICLE_CLASSES = ("car", "truck", "trailer", "bus", "construction_vehicle", "motorcycle", "bicycle")

NOUNS = {
    "car": ["car", "sedan", "hatchback", "station wagon", "SUV", "minivan", "jeep", "coupe", "compact car",
            "taxi", "police car", "convertible"],
    "truck": ["truck", "pickup truck", "box truck", "lorry", "delivery truck", "dump truck", "tow truck",
              "garbage truck", "fire truck", "semi-truck", "tanker truck", "flatbed truck"],
    "trailer": ["trailer", "semi-trailer", "cargo trailer", "container trailer", "flatbed trailer",
                "boat trailer", "camper trailer", "horse trailer", "utility trailer", "car-carrier trailer"],
    "bus": ["bus", "city bus", "school bus", "coach", "articulated bus", "double-decker bus", "shuttle bus",
            "minibus", "tour bus", "trolleybus"],
    "construction_vehicle": ["construction vehicle", "excavator", "bulldozer", "crane truck", "backhoe loader",
                             "road roller", "cement mixer", "forklift", "front loader", "asphalt paver",
                             "drilling rig", "skid-steer loader"],
    "motorcycle": ["motorcycle", "motorbike", "scooter", "moped", "dirt bike", "sport bike", "touring motorcycle",
                   "cruiser motorcycle", "motorcycle with a sidecar", "electric scooter"],
    "bicycle": ["bicycle", "bike", "road bike", "mountain bike", "city bike", "cargo bike", "tandem bicycle",
                "folding bike", "electric bicycle", "rental bike"],
}
SIZES = ["small", "large", "huge", "tiny", "compact", "long", "tall", "wide", "old", "new", "rusty", "shiny",
         "dirty", "clean", "battered"]
COLOURS = ["red", "blue", "white", "black", "silver", "grey", "yellow", "green", "orange", "brown", "dark blue",
           "beige", "purple", "two-tone"]
CONTEXTS = {
    "train": ["parked on the street", "at an intersection", "in a parking lot", "waiting at a traffic light",
              "driving on the highway", "next to the sidewalk", "on a rainy road", "in heavy traffic",
              "under a bridge", "near a construction site", "on a narrow lane", "outside a shop",
              "in the evening light", "at night under street lamps"],
    "heldout": ["beside a bus stop", "in a residential neighbourhood", "on a foggy morning", "near the harbour",
                "turning left at a junction", "in a tunnel", "behind a fence", "in front of an office building"],
}
TEMPLATES = {
    "train": ["a photo of a {size} {colour} {noun} {context}.",
              "a {colour} {noun} {context}.",
              "there is a {size} {noun} {context}.",
              "a {size} {colour} {noun}.",
              "a camera image of a {colour} {noun} {context}.",
              "this {noun} is {colour} and {size}, {context}.",
              "a {noun}, {size} and {colour}, seen {context}."],
    "heldout": ["a dashcam frame showing a {size} {colour} {noun} {context}.",
                "close-up of the {colour} {noun} {context}.",
                "someone left a {size} {colour} {noun} {context}.",
                "the picture shows one {size} {noun} painted {colour}, {context}."],
}
SPLITS = tuple(TEMPLATES)


@dataclass(frozen=True, eq=False)
class Descriptions:
    """Generated sentences and their subclass: texts [N], labels [N] (indices into classes)."""

    texts: tuple
    labels: tuple
    classes: tuple


def vehicle_descriptions(split: str = "train", per_class: int = 300, seed: int = 0,
                         classes=VEHICLE_CLASSES) -> Descriptions:
    """Return `per_class` distinct sentences per vehicle subclass drawn from the templates and contexts of `split`.

    Raises:
        InvalidValueError: unknown split or class, or more sentences asked than the split can make.
    """
    if split not in SPLITS:
        raise InvalidValueError(f"split: expected one of {SPLITS}, got {split!r}")
    if per_class < 1:
        raise InvalidValueError(f"per_class: must be >= 1, got {per_class}")
    unknown = [c for c in classes if c not in NOUNS]
    if unknown:
        raise InvalidValueError(f"classes: no attribute lists for {unknown} (known: {', '.join(NOUNS)})")
    rng = random.Random(f"{seed}-{split}")
    texts, labels = [], []
    for label, name in enumerate(classes):
        possible = len(NOUNS[name]) * len(SIZES) * len(COLOURS) * len(CONTEXTS[split]) * len(TEMPLATES[split])
        if per_class > possible // 4:
            raise InvalidValueError(f"per_class: {per_class} is too many for split {split!r} of {name} "
                                    f"(at most {possible // 4})")
        seen: set[str] = set()
        while len(seen) < per_class:
            text = rng.choice(TEMPLATES[split]).format(size=rng.choice(SIZES), colour=rng.choice(COLOURS),
                                                       noun=rng.choice(NOUNS[name]), context=rng.choice(CONTEXTS[split]))
            if text not in seen:
                seen.add(text)
                texts.append(text)
                labels.append(label)
    return Descriptions(tuple(texts), tuple(labels), tuple(classes))
