# ovrecon's shape-model parameters (ovrecon/proposals/shape.py), written by scripts/fit_shape_prior.py
# from synthetic training datasets that are not used for reporting (see docs/quality.md).
# size_mean: mean of the annotated (w, l, h) per class, used only for kinds a vocabulary does not list
# (a vocabulary's classes keep its means, the nuScenes class means); size_std: std of the
# annotated (w, l, h) per class (per annotation, so long-lived objects weigh more); full_view_ratio:
# the 90th percentile of visible over annotated footprint extent (w, l) per class, at most 1
# (FULL_VIEW_QUANTILE: the best-seen views show what a fully seen object spans); far_share: of what
# a view leaves unseen of each footprint extent (w, l) beyond full_view_ratio, the share on its far
# side from the sensor, the weighted median that minimises the summed centre error, in [0.5, 1],
# over views that span the other extent (FULL_OTHER_AXIS), not fragments.
# frequency: share of each class among LiDAR clusters matched to GT; background_prior: share of
# clusters matched to no object; high_point_share: share of (object, background) clusters with >= 5
# returns above 4.6 m over their footprint (ClusterConfig.high_point_height); histograms: counts of
# ground clearance, top spread and edge fit per class, for all objects and for background, and of
# the background clusters' visible log length, log width and height; visible_height: measured
# visible heights per class; speed: measured speeds (sweeps spanning >= 0.3 s) per class and background.
# far_share was fitted later than the rest (by the same script, on the same 24 datasets, with the
# clustering of 1672620); the other fields are those of the fit named in `source`.
# full_by_ray_angle refitted by --update from synth-seed101, synth-seed102, synth-seed103, synth-seed104, synth-seed109, synth-seed110, synth-seed111, synth-seed112, synth-seed113, synth-seed114, synth-seed115, synth-seed116, synth-seed117, synth-seed118, synth-seed119, synth-seed120, synth-seed121, synth-seed122, synth-seed123, synth-seed124, synth-seed125, synth-seed126, synth-seed127, synth-seed128 (--sweeps 10).
version: 1
size_std:
  barrier: [0.184, 0.061, 0.077]
  bicycle: [0.063, 0.103, 0.301]
  bus: [0.085, 0.847, 0.224]
  car: [0.186, 0.446, 0.211]
  construction_vehicle: [0.205, 0.984, 0.351]
  motorcycle: [0.069, 0.145, 0.192]
  pedestrian: [0.078, 0.113, 0.097]
  stroller: [0.046, 0.072, 0.062]
  traffic_cone: [0.035, 0.037, 0.118]
  trailer: [0.106, 1.208, 0.253]
  truck: [0.215, 1.338, 0.462]
  wheelchair: [0.032, 0.085, 0.054]
size_mean:
  barrier: [2.472, 0.505, 0.963]
  bicycle: [0.596, 1.715, 1.262]
  bus: [2.911, 10.923, 3.481]
  car: [1.942, 4.557, 1.735]
  construction_vehicle: [2.769, 6.124, 3.212]
  motorcycle: [0.787, 2.108, 1.443]
  pedestrian: [0.672, 0.729, 1.763]
  stroller: [0.597, 0.933, 1.07]
  traffic_cone: [0.404, 0.405, 1.065]
  trailer: [2.877, 11.74, 3.936]
  truck: [2.501, 6.89, 2.921]
  wheelchair: [0.683, 1.097, 1.301]
full_view_ratio:
  barrier: [0.911, 0.975]
  bicycle: [0.87, 0.939]
  bus: [0.989, 1.0]
  car: [0.978, 0.991]
  construction_vehicle: [0.97, 0.985]
  motorcycle: [0.845, 0.954]
  pedestrian: [0.779, 1.0]
  stroller: [0.813, 1.0]
  traffic_cone: [0.358, 0.438]
  trailer: [0.974, 0.993]
  truck: [0.991, 0.997]
  wheelchair: [0.899, 0.946]
far_share:
  barrier: [1.0, 0.768]
  bicycle: [0.529, 1.0]
  bus: [0.998, 0.999]
  car: [0.969, 0.997]
  construction_vehicle: [1.0, 1.0]
  motorcycle: [0.581, 0.726]
  pedestrian: [0.564, 0.645]
  stroller: [1.0, 0.787]
  traffic_cone: [0.923, 0.744]
  trailer: [1.0, 1.0]
  truck: [0.986, 0.998]
  wheelchair: [1.0, 0.5]
frequency: {barrier: 0.0308, bicycle: 0.0182, bus: 0.0575, car: 0.4243, construction_vehicle: 0.035, motorcycle: 0.0197, pedestrian: 0.192, stroller: 0.014, traffic_cone: 0.0268, trailer: 0.0736, truck: 0.0948,
  wheelchair: 0.0133}
background_prior: 0.462
high_point_share: [0.006, 0.815]
histograms:
  clearance:
    edges: [0.25, 0.4, 0.55, 0.7, 0.85, 1.0, 1.15, 1.3, 1.45, 1.6, 1.75, 1.9, 2.05, 2.2, 2.35, 2.5, 2.65, 2.8, 2.95, 3.1, 3.25, 3.4, 3.55, 3.7, 3.85, 4.0]
    counts:
      objects: [3531, 1546, 1341, 1195, 983, 495, 316, 135, 50, 8, 663, 1, 12, 10, 11, 13, 28, 16, 14, 5, 3, 3, 14, 19, 23]
      background: [647, 902, 1024, 752, 808, 352, 96, 77, 25, 7, 1650, 23, 41, 43, 43, 150, 303, 128, 99, 189, 644, 313, 277, 221, 155]
      barrier: [201, 60, 41, 14, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bicycle: [111, 43, 11, 17, 5, 2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bus: [211, 102, 101, 57, 35, 21, 12, 4, 0, 0, 33, 0, 0, 0, 1, 4, 2, 8, 7, 0, 0, 1, 1, 0, 0]
      car: [1673, 631, 600, 469, 482, 206, 113, 35, 13, 0, 206, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      construction_vehicle: [139, 38, 30, 14, 21, 9, 8, 11, 10, 4, 44, 1, 10, 7, 3, 2, 6, 2, 2, 3, 0, 0, 1, 0, 0]
      motorcycle: [82, 64, 36, 9, 11, 3, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      pedestrian: [495, 285, 305, 316, 241, 102, 71, 41, 20, 3, 123, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      stroller: [36, 51, 22, 21, 12, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [218, 48, 8, 4, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [132, 66, 19, 108, 60, 39, 98, 16, 2, 1, 161, 0, 1, 0, 2, 1, 1, 2, 1, 2, 0, 2, 12, 19, 23]
      truck: [184, 116, 143, 155, 101, 106, 13, 27, 5, 0, 96, 0, 0, 3, 4, 6, 19, 4, 4, 0, 3, 0, 0, 0, 0]
      wheelchair: [49, 42, 25, 11, 8, 3, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  top_spread:
    edges: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0]
    counts:
      objects: [6387, 521, 389, 198, 179, 186, 174, 299, 775, 600, 301, 184, 140, 56, 26, 18, 0, 2, 0, 0]
      background: [6851, 624, 561, 302, 247, 272, 44, 11, 15, 16, 6, 2, 5, 4, 4, 2, 1, 2, 0, 0]
      barrier: [101, 76, 88, 23, 7, 17, 5, 2, 1, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bicycle: [55, 6, 1, 3, 9, 22, 14, 9, 10, 13, 26, 14, 8, 0, 0, 0, 0, 0, 0, 0]
      bus: [388, 98, 44, 18, 17, 9, 5, 8, 12, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      car: [1983, 199, 47, 43, 44, 53, 105, 229, 684, 518, 199, 135, 110, 51, 19, 9, 0, 0, 0, 0]
      construction_vehicle: [107, 13, 6, 2, 6, 27, 13, 24, 32, 41, 42, 27, 9, 2, 7, 7, 0, 0, 0, 0]
      motorcycle: [58, 8, 1, 4, 17, 22, 16, 18, 20, 17, 18, 2, 5, 0, 0, 0, 0, 0, 0, 0]
      pedestrian: [1961, 0, 12, 16, 2, 5, 2, 2, 1, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0]
      stroller: [135, 2, 2, 1, 1, 0, 0, 1, 0, 2, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [280, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [572, 86, 68, 10, 29, 2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      truck: [630, 32, 120, 78, 47, 27, 12, 6, 11, 3, 7, 2, 7, 3, 0, 2, 0, 2, 0, 0]
      wheelchair: [117, 1, 0, 0, 0, 2, 1, 0, 4, 5, 6, 3, 0, 0, 0, 0, 0, 0, 0, 0]
  edge_fit:
    edges: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0]
    counts:
      objects: [796, 1361, 1073, 1050, 1092, 1207, 1025, 938, 773, 494, 327, 162, 69, 34, 34, 0, 0, 0, 0, 0]
      background: [491, 1125, 2065, 821, 774, 714, 671, 663, 555, 402, 206, 125, 153, 123, 67, 14, 0, 0, 0, 0]
      barrier: [7, 44, 83, 66, 47, 31, 17, 9, 8, 2, 0, 1, 1, 3, 2, 0, 0, 0, 0, 0]
      bicycle: [0, 3, 9, 11, 11, 19, 12, 9, 12, 35, 33, 19, 12, 4, 1, 0, 0, 0, 0, 0]
      bus: [140, 262, 77, 23, 23, 18, 5, 8, 4, 8, 2, 5, 5, 2, 18, 0, 0, 0, 0, 0]
      car: [271, 416, 407, 648, 683, 653, 449, 305, 216, 154, 92, 65, 37, 21, 11, 0, 0, 0, 0, 0]
      construction_vehicle: [17, 27, 33, 51, 41, 26, 45, 44, 42, 13, 13, 10, 3, 0, 0, 0, 0, 0, 0, 0]
      motorcycle: [1, 7, 4, 2, 11, 34, 21, 35, 41, 22, 18, 6, 1, 1, 2, 0, 0, 0, 0, 0]
      pedestrian: [32, 37, 29, 47, 113, 260, 348, 405, 331, 209, 137, 50, 5, 0, 0, 0, 0, 0, 0, 0]
      stroller: [2, 4, 17, 24, 34, 41, 21, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [0, 3, 16, 15, 20, 32, 36, 54, 61, 28, 15, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [121, 241, 251, 76, 37, 24, 10, 4, 2, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0]
      truck: [205, 317, 146, 82, 61, 49, 30, 27, 26, 16, 17, 6, 4, 3, 0, 0, 0, 0, 0, 0]
      wheelchair: [0, 0, 1, 5, 11, 20, 31, 35, 30, 6, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  log_length:
    edges: [-2.9957, -2.7292, -2.4627, -2.1961, -1.9296, -1.663, -1.3965, -1.13, -0.8634, -0.5969, -0.3303, -0.0638, 0.2027, 0.4693, 0.7358, 1.0023, 1.2689, 1.5354, 1.802, 2.0685, 2.335, 2.6016, 2.8681,
      3.1347, 3.4012]
    counts:
      objects: [215, 113, 51, 141, 189, 89, 206, 294, 806, 1093, 739, 527, 770, 1206, 765, 422, 1247, 790, 284, 183, 269, 28, 4, 4]
      background: [1227, 405, 85, 259, 727, 463, 307, 136, 154, 183, 238, 178, 299, 632, 1113, 506, 201, 234, 253, 266, 323, 286, 128, 366]
  log_width:
    edges: [-2.9957, -2.7286, -2.4615, -2.1944, -1.9273, -1.6602, -1.393, -1.1259, -0.8588, -0.5917, -0.3246, -0.0575, 0.2096, 0.4768, 0.7439, 1.011, 1.2781, 1.5452, 1.8123, 2.0794]
    counts:
      objects: [1319, 444, 349, 388, 247, 375, 614, 952, 1144, 547, 366, 276, 546, 1668, 814, 386, 0, 0, 0]
      background: [3418, 447, 523, 666, 495, 284, 137, 110, 106, 150, 165, 459, 650, 594, 304, 142, 118, 84, 117]
  height:
    edges: [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5]
    counts:
      objects: [0, 274, 794, 1371, 1296, 1471, 772, 2309, 82, 151, 296, 421, 351, 351, 206, 290, 0, 0]
      background: [0, 26, 134, 75, 26, 20, 10, 45, 3, 2, 172, 667, 1165, 804, 1440, 4380, 0, 0]
  visible_height:
    edges: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.4, 2.6, 2.8, 3.0, 3.2, 3.4, 3.6, 3.8, 4.0, 4.2, 4.4]
    counts:
      objects: [0, 93, 396, 840, 1110, 1050, 1023, 1146, 384, 2245, 65, 85, 180, 278, 342, 317, 280, 172, 171, 258, 0, 0]
      background: [0, 6, 50, 135, 44, 22, 16, 15, 4, 44, 2, 2, 3, 301, 536, 1097, 411, 956, 1342, 3983, 0, 0]
      barrier: [0, 4, 33, 106, 168, 9, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bicycle: [0, 3, 6, 17, 28, 60, 15, 37, 24, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bus: [0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 0, 15, 49, 150, 163, 98, 72, 42, 9, 0, 0]
      car: [0, 57, 177, 481, 534, 639, 695, 672, 234, 912, 26, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      construction_vehicle: [0, 0, 8, 18, 2, 1, 2, 11, 10, 41, 15, 12, 42, 48, 72, 44, 26, 10, 3, 0, 0, 0]
      motorcycle: [0, 0, 2, 5, 42, 45, 59, 53, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      pedestrian: [0, 3, 12, 68, 69, 91, 193, 365, 115, 1084, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0]
      stroller: [0, 0, 4, 19, 49, 70, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [0, 0, 2, 47, 167, 58, 6, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [0, 5, 145, 53, 12, 11, 0, 0, 0, 0, 0, 0, 0, 0, 7, 30, 103, 46, 109, 247, 0, 0]
      truck: [0, 21, 6, 17, 25, 1, 6, 0, 0, 208, 24, 72, 123, 181, 112, 80, 53, 44, 16, 0, 0, 0]
      wheelchair: [0, 0, 1, 7, 14, 65, 43, 8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0]
  speed:
    edges: [0.0, 0.3, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 40.0]
    counts:
      objects: [6528, 90, 588, 15, 263, 443, 504, 1079, 623, 252, 39, 11, 0]
      background: [8016, 0, 5, 8, 163, 161, 100, 149, 93, 84, 64, 47, 79]
      barrier: [309, 0, 1, 5, 2, 2, 0, 1, 0, 1, 0, 0, 0]
      bicycle: [121, 0, 0, 0, 30, 33, 6, 0, 0, 0, 0, 0, 0]
      bus: [203, 1, 2, 0, 36, 33, 20, 192, 80, 26, 7, 0, 0]
      car: [2317, 0, 3, 7, 148, 274, 353, 664, 453, 183, 21, 5, 0]
      construction_vehicle: [352, 0, 0, 0, 3, 6, 2, 1, 1, 0, 0, 0, 0]
      motorcycle: [107, 0, 0, 0, 15, 17, 21, 28, 8, 6, 4, 0, 0]
      pedestrian: [1364, 77, 561, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0]
      stroller: [130, 6, 8, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0]
      traffic_cone: [280, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [736, 0, 5, 3, 3, 3, 4, 6, 3, 1, 2, 2, 0]
      truck: [484, 0, 0, 0, 24, 75, 98, 186, 78, 35, 5, 4, 0]
      wheelchair: [125, 6, 8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
source: 'scripts/fit_shape_prior.py: 10435 object and 8969 background clusters of synth-seed101, synth-seed102, synth-seed103, synth-seed104, synth-seed109, synth-seed110, synth-seed111, synth-seed112,
  synth-seed113, synth-seed114, synth-seed115, synth-seed116, synth-seed117, synth-seed118, synth-seed119, synth-seed120, synth-seed121, synth-seed122, synth-seed123, synth-seed124, synth-seed125, synth-seed126,
  synth-seed127, synth-seed128 (--sweeps 10)'
full_by_ray_angle:
  objects:
  - [0.149, 0.46, 0.422, 0.418, 0.402, 0.438]
  - [0.504, 0.569, 0.667, 0.665, 0.678, 0.485]
  barrier:
  - [0.301, 0.509, 0.619, 0.321, 0.138, 0.039]
  - [0.936, 0.907, 0.922, 0.913, 0.864, 0.472]
  bicycle:
  - [0.22, 0.633, 0.711, 0.633, 0.811, 0.78]
  - [0.266, 0.183, 0.328, 0.444, 0.47, 0.401]
  bus:
  - [0.089, 0.807, 0.882, 0.868, 0.843, 0.766]
  - [0.29, 0.836, 0.677, 0.424, 0.494, 0.369]
  car:
  - [0.163, 0.484, 0.44, 0.394, 0.563, 0.82]
  - [0.586, 0.692, 0.719, 0.612, 0.709, 0.828]
  construction_vehicle:
  - [0.045, 0.294, 0.191, 0.58, 0.44, 0.451]
  - [0.212, 0.455, 0.302, 0.705, 0.496, 0.386]
  motorcycle:
  - [0.097, 0.635, 0.802, 0.852, 0.8, 0.818]
  - [0.215, 0.248, 0.407, 0.683, 0.513, 0.17]
  pedestrian:
  - [0.32, 0.462, 0.321, 0.341, 0.284, 0.221]
  - [0.392, 0.393, 0.734, 0.766, 0.767, 0.473]
  stroller:
  - [0.107, 0.251, 0.232, 0.411, 0.231, 0.423]
  - [0.503, 0.679, 0.552, 0.894, 0.882, 0.79]
  traffic_cone:
  - [0.067, 0.215, 0.225, 0.29, 0.435, 0.473]
  - [0.769, 0.819, 0.741, 0.545, 0.508, 0.254]
  trailer:
  - [0.171, 0.194, 0.387, 0.285, 0.32, 0.308]
  - [0.383, 0.3, 0.429, 0.288, 0.085, 0.034]
  truck:
  - [0.092, 0.473, 0.507, 0.891, 0.857, 0.684]
  - [0.398, 0.585, 0.534, 0.898, 0.835, 0.53]
  wheelchair:
  - [0.083, 0.219, 0.252, 0.448, 0.334, 0.34]
  - [0.502, 0.699, 0.799, 0.901, 0.78, 0.781]
