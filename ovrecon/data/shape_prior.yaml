# ovrecon's shape-model parameters (ovrecon/proposals/shape.py), written by scripts/fit_shape_prior.py
# from synthetic training datasets that are not used for reporting (see docs/quality.md).
# Size means are not here: the vocabulary's (nuScenes class means) are used; size_std: std of the
# annotated (w, l, h) per class (per annotation, so long-lived objects weigh more).
# frequency: share of each class among LiDAR clusters matched to GT; background_prior: share of
# clusters matched to no object; classes: mean and std of ground clearance and top spread of the
# matched clusters; high_point_share: share of (object, background) clusters with >= 5 returns
# above 4.6 m over their footprint (ClusterConfig.high_point_height).
version: 1
size_std:
  barrier:
  - 0.162
  - 0.041
  - 0.026
  bicycle:
  - 0.05
  - 0.093
  - 0.313
  bus:
  - 0.072
  - 0.833
  - 0.169
  car:
  - 0.188
  - 0.448
  - 0.207
  construction_vehicle:
  - 0.235
  - 1.409
  - 0.126
  motorcycle:
  - 0.054
  - 0.114
  - 0.174
  pedestrian:
  - 0.083
  - 0.111
  - 0.096
  stroller:
  - 0.048
  - 0.084
  - 0.06
  traffic_cone:
  - 0.029
  - 0.036
  - 0.129
  trailer:
  - 0.086
  - 0.847
  - 0.238
  truck:
  - 0.206
  - 1.354
  - 0.44
  wheelchair:
  - 0.038
  - 0.058
  - 0.034
classes:
  barrier:
    clearance:
    - 0.456
    - 0.162
    top_spread:
    - 0.092
    - 0.08
  bicycle:
    clearance:
    - 0.492
    - 0.242
    top_spread:
    - 0.21
    - 0.176
  bus:
    clearance:
    - 0.624
    - 0.495
    top_spread:
    - 0.326
    - 0.344
  car:
    clearance:
    - 0.642
    - 0.346
    top_spread:
    - 0.278
    - 0.239
  construction_vehicle:
    clearance:
    - 0.997
    - 0.787
    top_spread:
    - 0.335
    - 0.247
  motorcycle:
    clearance:
    - 0.484
    - 0.177
    top_spread:
    - 0.21
    - 0.195
  pedestrian:
    clearance:
    - 0.762
    - 0.403
    top_spread:
    - 0.014
    - 0.065
  stroller:
    clearance:
    - 0.548
    - 0.196
    top_spread:
    - 0.093
    - 0.151
  traffic_cone:
    clearance:
    - 0.373
    - 0.061
    top_spread:
    - 0.0
    - 0.05
  trailer:
    clearance:
    - 1.031
    - 0.642
    top_spread:
    - 0.05
    - 0.062
  truck:
    clearance:
    - 0.84
    - 0.578
    top_spread:
    - 0.174
    - 0.17
  wheelchair:
    clearance:
    - 0.53
    - 0.366
    top_spread:
    - 0.154
    - 0.212
background:
  clearance:
  - 1.662
  - 1.166
  top_spread:
  - 0.065
  - 0.112
high_point_share:
- 0.005
- 0.745
frequency:
  barrier: 0.0219
  bicycle: 0.0185
  bus: 0.037
  car: 0.4781
  construction_vehicle: 0.048
  motorcycle: 0.0254
  pedestrian: 0.1632
  stroller: 0.0137
  traffic_cone: 0.0302
  trailer: 0.059
  truck: 0.0878
  wheelchair: 0.0171
background_prior: 0.434
source: 'scripts/fit_shape_prior.py: 1458 object and 1120 background clusters of seed101,
  seed102, seed103, seed104 (--sweeps 10)'
