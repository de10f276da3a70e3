# ovrecon's default vocabulary: the ten nuScenes detection classes with OVBEVSeg's base/novel split.
#
# Each class has:
#   prompts:    names given to the vision-language model (synonyms; the first is the display name),
#               taken from the nuScenes category descriptions (e.g. vehicle.car: "sedans, hatch-backs,
#               wagons, vans, mini-vans, SUVs and jeeps"; vehicle.truck includes pick-ups and lorries);
#   split:      base | novel | other. OVBEVSeg trains on base (car, trailer, construction_vehicle,
#               pedestrian, bicycle) and evaluates novel (truck, bus, motorcycle); traffic_cone and
#               barrier are in neither set of the paper, so they are "other": labeled and rasterized,
#               but outside the base/novel means;
#   size_prior: mean and std of (w, l, h) in metres (nuScenes wlh: width across, length along the heading).
#
# Size-prior means: the per-class anchor sizes of mmdetection3d's SSN nuScenes config
# (configs/ssn/ssn_hv_secfpn_sbn-all_16xb2-2x_nus-3d.py, "sizes", listed as l, w, h), which are the
# class means over the nuScenes train set. No published per-class std was found; the stds below are
# estimates (spread of the sub-types each class merges, e.g. pick-ups to semi-tractors for truck,
# bicycles with and without rider), checked against the 69 boxes of the real keyframe in
# ../shared/fixtures (scene-0061): car std (0.12, 0.32, 0.21), pedestrian (0.10, 0.10, 0.10),
# barrier (0.07, 0.05, 0.08) but a mean thickness of 0.69 (hence barrier l std 0.25), all inside the stds used here.
#
# templates: "vild" = ViLD's 63 hand-crafted templates with its "This is ..." prefix
# (tensorflow/tpu models/official/detection/projects/vild), or an explicit list of strings with one
# "{}" (and optionally "{article}") each.
version: 1
templates: vild
classes:
  - name: car
    split: base
    prompts: [car, sedan, hatchback, SUV, van, jeep]
    size_prior: {mean: [1.95, 4.61, 1.72], std: [0.20, 0.45, 0.25]}
  - name: truck
    split: novel
    prompts: [truck, lorry, pickup truck, semi-truck, box truck, dump truck]
    size_prior: {mean: [2.46, 6.74, 2.73], std: [0.45, 2.20, 0.65]}
  - name: trailer
    split: base
    prompts: [trailer, semi-trailer, container trailer, truck trailer]
    size_prior: {mean: [2.87, 12.01, 3.82], std: [0.40, 3.50, 0.55]}
  - name: bus
    split: novel
    prompts: [bus, city bus, articulated bus, coach bus]
    size_prior: {mean: [2.94, 11.19, 3.47], std: [0.25, 2.00, 0.40]}
  - name: construction_vehicle
    split: base
    prompts: [construction vehicle, excavator, bulldozer, crane, road roller, backhoe loader]
    size_prior: {mean: [2.73, 6.38, 3.13], std: [0.60, 2.50, 0.90]}
  - name: bicycle
    split: base
    prompts: [bicycle, bike, cyclist]
    size_prior: {mean: [0.60, 1.68, 1.27], std: [0.14, 0.25, 0.35]}
  - name: motorcycle
    split: novel
    prompts: [motorcycle, motorbike, scooter, moped, vespa]
    size_prior: {mean: [0.76, 2.10, 1.44], std: [0.20, 0.35, 0.30]}
  - name: pedestrian
    split: base
    prompts: [pedestrian, person, adult, child, construction worker, police officer]
    size_prior: {mean: [0.66, 0.73, 1.76], std: [0.14, 0.17, 0.18]}
  - name: traffic_cone
    split: other
    prompts: [traffic cone, road cone, safety cone]
    size_prior: {mean: [0.40, 0.40, 1.06], std: [0.10, 0.10, 0.25]}
  - name: barrier
    split: other
    prompts: [barrier, road barrier, concrete barrier, water-filled barrier, jersey barrier]
    size_prior: {mean: [2.49, 0.49, 0.98], std: [0.60, 0.25, 0.15]}

# Classes users can add by name (`--classes stroller,wheelchair`); they join as novel classes.
# nuScenes categories outside the ten detection classes; no published size statistics were found,
# so these priors are estimates from typical product dimensions (a stroller ~0.6 x 0.9 x 1.05 m,
# a wheelchair with its user ~0.65 x 1.05 x 1.3 m) and the nuScenes category descriptions.
extras:
  - name: stroller
    split: novel
    prompts: [stroller, baby stroller, pram, pushchair]
    size_prior: {mean: [0.60, 0.95, 1.08], std: [0.12, 0.20, 0.15]}
  - name: wheelchair
    split: novel
    prompts: [wheelchair, person in a wheelchair, electric wheelchair]
    size_prior: {mean: [0.68, 1.08, 1.30], std: [0.12, 0.20, 0.20]}
  - name: personal_mobility
    split: novel
    prompts: [electric scooter, kick scooter, segway, hoverboard]
    size_prior: {mean: [0.55, 1.10, 1.60], std: [0.15, 0.25, 0.25]}
  - name: animal
    split: novel
    prompts: [animal, dog, cat]
    size_prior: {mean: [0.35, 0.85, 0.65], std: [0.15, 0.35, 0.25]}
  - name: emergency_vehicle
    split: novel
    prompts: [ambulance, police car, fire truck]
    size_prior: {mean: [2.20, 5.80, 2.40], std: [0.30, 1.50, 0.50]}
  - name: pushable_pullable
    split: novel
    prompts: [shopping cart, trolley, wheelbarrow, dolly]
    size_prior: {mean: [0.65, 0.95, 1.00], std: [0.20, 0.30, 0.25]}
