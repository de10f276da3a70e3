"""What the synthetic world can hold: object classes, their nuScenes categories and size statistics.

Convention:
    Sizes are nuScenes ``wlh`` (width across the heading, length along it, height), in metres.
    Each class draws its size from independent normal distributions (mean, std) truncated to
    [mean - 2 std, mean + 2 std]; the means are the nuScenes detection classes' average box sizes
    (those mmdet3d's nuScenes anchors use), the spreads are typical of the real annotations.
    A class lists the placements it can take (`parked`, `lane`, `bike_lane`, `sidewalk`,
    `works`), chosen with the given weights; a placement fixes where the object stands, whether
    it moves, and its attributes.
"""

from __future__ import annotations

from dataclasses import dataclass

# Every nuScenes v1.0 category, in the official order, with the `index` nuScenes-lidarseg gives it.
NUSCENES_CATEGORIES = (
    ("noise", "Any lidar return that does not correspond to a physical object."),
    ("animal", "All animals, e.g. cats, rats, dogs, deer, birds."),
    ("human.pedestrian.adult", "Adult subcategory."),
    ("human.pedestrian.child", "Child subcategory."),
    ("human.pedestrian.construction_worker", "Construction worker"),
    ("human.pedestrian.personal_mobility", "A small electric or self-propelled vehicle, e.g. skateboard, segway."),
    ("human.pedestrian.police_officer", "Police officer."),
    ("human.pedestrian.stroller", "Strollers. If a person is in the stroller, include in the annotation."),
    ("human.pedestrian.wheelchair", "Wheelchairs. If a person is in the wheelchair, include in the annotation."),
    ("movable_object.barrier", "Temporary road barrier placed in the scene in order to redirect traffic."),
    ("movable_object.debris", "Movable object that is left on the driveable surface."),
    ("movable_object.pushable_pullable", "Objects that a pedestrian may push or pull, e.g. dolley, wheel barrow."),
    ("movable_object.trafficcone", "All types of traffic cone."),
    ("static_object.bicycle_rack", "Area or device intended to park or secure the bicycles in a row."),
    ("vehicle.bicycle", "Human or electric powered 2-wheeled vehicle designed to travel at lower speeds."),
    ("vehicle.bus.bendy", "Bendy bus subcategory. Annotate each section of the bendy bus individually."),
    ("vehicle.bus.rigid", "Rigid bus subcategory."),
    ("vehicle.car", "Vehicle designed primarily for personal use, e.g. sedans, hatch-backs, wagons, vans."),
    ("vehicle.construction", "Vehicles primarily designed for construction. Typically very slow moving or stationary."),
    ("vehicle.emergency.ambulance", "All types of ambulances."),
    ("vehicle.emergency.police", "All types of police vehicles."),
    ("vehicle.motorcycle", "Gasoline or electric powered 2-wheeled vehicle designed to move rapidly."),
    ("vehicle.trailer", "Any vehicle trailer, both for trucks, cars and bikes."),
    ("vehicle.truck", "Vehicles primarily designed to haul cargo including pick-ups, lorrys, trucks and semi-tractors."),
)

# nuScenes attributes, in the official order.
NUSCENES_ATTRIBUTES = (
    ("vehicle.moving", "Vehicle is moving."),
    ("vehicle.stopped", "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move."),
    ("vehicle.parked", "Vehicle is stationary (usually for longer duration) with no immediate intent to move."),
    ("cycle.with_rider", "There is a rider on the bicycle or motorcycle."),
    ("cycle.without_rider", "There is NO rider on the bicycle or motorcycle."),
    ("pedestrian.sitting_lying_down", "The human is sitting or lying down."),
    ("pedestrian.standing", "The human is standing."),
    ("pedestrian.moving", "The human is moving."),
)

# nuScenes visibility levels: token, level, description.
NUSCENES_VISIBILITY = (
    ("1", "v0-40", "visibility of whole object is between 0 and 40%"),
    ("2", "v40-60", "visibility of whole object is between 40 and 60%"),
    ("3", "v60-80", "visibility of whole object is between 60 and 80%"),
    ("4", "v80-100", "visibility of whole object is between 80 and 100%"),
)


@dataclass(frozen=True)
class ClassSpec:
    """One synthetic object class: its nuScenes category, size distribution and placements.

    Attributes:
        name: ovrecon class name (a detection class or an open-vocabulary extra).
        category: nuScenes category name written to the tables.
        wlh_mean: mean size (w, l, h), metres.
        wlh_std: standard deviation of each size component, metres.
        placements: (placement, weight) pairs; see the module docstring.
        rate: expected number of objects per 100 m of street (both sides together).
        kind: attribute family: "vehicle", "cycle", "pedestrian" or "none".
    """

    name: str
    category: str
    wlh_mean: tuple[float, float, float]
    wlh_std: tuple[float, float, float]
    placements: tuple[tuple[str, float], ...]
    rate: float
    kind: str


CLASS_SPECS: dict[str, ClassSpec] = {
    spec.name: spec
    for spec in (
        ClassSpec("car", "vehicle.car", (1.95, 4.62, 1.73), (0.18, 0.45, 0.22),
                  (("parked", 0.55), ("lane", 0.45)), 14.0, "vehicle"),
        ClassSpec("truck", "vehicle.truck", (2.52, 6.94, 2.84), (0.25, 1.40, 0.45),
                  (("parked", 0.5), ("lane", 0.5)), 2.0, "vehicle"),
        ClassSpec("bus", "vehicle.bus.rigid", (2.94, 11.19, 3.47), (0.10, 0.90, 0.20),
                  (("lane", 0.7), ("parked", 0.3)), 0.7, "vehicle"),
        ClassSpec("trailer", "vehicle.trailer", (2.92, 12.28, 3.87), (0.12, 1.60, 0.25),
                  (("parked", 1.0),), 0.5, "vehicle"),
        ClassSpec("construction_vehicle", "vehicle.construction", (2.85, 6.37, 3.19), (0.25, 1.00, 0.35),
                  (("works", 1.0),), 0.5, "vehicle"),
        ClassSpec("pedestrian", "human.pedestrian.adult", (0.67, 0.73, 1.77), (0.08, 0.12, 0.10),
                  (("sidewalk", 1.0),), 14.0, "pedestrian"),
        ClassSpec("bicycle", "vehicle.bicycle", (0.60, 1.70, 1.28), (0.06, 0.10, 0.12),
                  (("bike_lane", 0.5), ("sidewalk_parked", 0.5)), 2.0, "cycle"),
        ClassSpec("motorcycle", "vehicle.motorcycle", (0.77, 2.11, 1.47), (0.07, 0.15, 0.12),
                  (("lane", 0.4), ("parked", 0.6)), 1.2, "cycle"),
        ClassSpec("traffic_cone", "movable_object.trafficcone", (0.41, 0.41, 1.07), (0.04, 0.04, 0.12),
                  (("works", 1.0),), 4.0, "none"),
        ClassSpec("barrier", "movable_object.barrier", (2.53, 0.50, 0.98), (0.20, 0.06, 0.08),
                  (("works", 1.0),), 4.0, "none"),
        ClassSpec("stroller", "human.pedestrian.stroller", (0.60, 0.95, 1.08), (0.05, 0.08, 0.06),
                  (("sidewalk", 1.0),), 0.8, "pedestrian"),
        ClassSpec("wheelchair", "human.pedestrian.wheelchair", (0.68, 1.08, 1.30), (0.04, 0.08, 0.06),
                  (("sidewalk", 1.0),), 0.6, "pedestrian"),
    )
}

SYNTH_CLASSES = tuple(CLASS_SPECS)  # every class `--classes` accepts, in a fixed order


def attributes_for(kind: str, moving: bool, parked: bool, rider: bool) -> tuple[str, ...]:
    """Return the nuScenes attribute names of an object of attribute family `kind`."""
    if kind == "vehicle":
        return ("vehicle.moving",) if moving else (("vehicle.parked",) if parked else ("vehicle.stopped",))
    if kind == "cycle":
        return ("cycle.with_rider",) if rider else ("cycle.without_rider",)
    if kind == "pedestrian":
        return ("pedestrian.moving",) if moving else ("pedestrian.standing",)
    return ()
