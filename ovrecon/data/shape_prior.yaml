# ovrecon's shape-model parameters (ovrecon/proposals/shape.py), written by scripts/fit_shape_prior.py
# from synthetic training datasets that are not used for reporting (see docs/quality.md).
# size_mean: mean of the annotated (w, l, h) per class, used only for kinds a vocabulary does not list
# (a vocabulary's classes keep its means, the nuScenes class means); size_std: std of the
# annotated (w, l, h) per class (per annotation, so long-lived objects weigh more); full_view_ratio:
# the 90th percentile of visible over annotated footprint extent (w, l) per class, at most 1
# (FULL_VIEW_QUANTILE: the best-seen views show what a fully seen object spans).
# frequency: share of each class among LiDAR clusters matched to GT; background_prior: share of
# clusters matched to no object; merge_share: share of the matched clusters' footprint sides that
# exceed the annotated side by more than 0.5 m (the cluster holds a neighbour), merge_span: the
# 95th percentile of that excess; high_point_share: share of (object, background) clusters with >= 5
# returns above 4.6 m over their footprint (ClusterConfig.high_point_height); histograms: counts of
# ground clearance, top spread and edge fit per class, for all objects and for background, and of
# the background clusters' visible log length, log width and height; visible_height: measured
# visible heights per class; speed: measured speeds (sweeps spanning >= 0.3 s) per class and background.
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
  bicycle: [0.871, 0.939]
  bus: [0.989, 1.0]
  car: [0.98, 0.994]
  construction_vehicle: [0.97, 0.985]
  motorcycle: [0.845, 0.954]
  pedestrian: [0.778, 1.0]
  stroller: [0.817, 1.0]
  traffic_cone: [0.358, 0.438]
  trailer: [0.974, 0.993]
  truck: [0.992, 0.997]
  wheelchair: [0.901, 0.936]
frequency: {barrier: 0.0318, bicycle: 0.0188, bus: 0.0595, car: 0.4054, construction_vehicle: 0.0361, motorcycle: 0.0204, pedestrian: 0.1984, stroller: 0.0145, traffic_cone: 0.0277, trailer: 0.0761, truck: 0.0975,
  wheelchair: 0.0138}
background_prior: 0.47
merge_share: 0.0132
merge_span: 5.2
high_point_share: [0.006, 0.815]
histograms:
  clearance:
    edges: [0.25, 0.4, 0.55, 0.7, 0.85, 1.0, 1.15, 1.3, 1.45, 1.6, 1.75, 1.9, 2.05, 2.2, 2.35, 2.5, 2.65, 2.8, 2.95, 3.1, 3.25, 3.4, 3.55, 3.7, 3.85, 4.0]
    counts:
      objects: [3455, 1506, 1346, 1175, 950, 429, 264, 135, 49, 8, 609, 1, 12, 10, 11, 13, 28, 16, 14, 5, 3, 3, 14, 19, 23]
      background: [649, 899, 1026, 748, 809, 351, 94, 76, 27, 7, 1650, 23, 40, 43, 43, 151, 303, 128, 99, 186, 644, 312, 277, 221, 155]
      barrier: [201, 60, 41, 14, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bicycle: [111, 43, 11, 17, 5, 2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bus: [212, 103, 101, 57, 35, 21, 11, 4, 0, 0, 33, 0, 0, 0, 1, 4, 2, 8, 7, 0, 0, 1, 1, 0, 0]
      car: [1602, 587, 605, 449, 447, 139, 62, 34, 12, 0, 157, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      construction_vehicle: [138, 38, 31, 14, 21, 9, 8, 11, 10, 4, 44, 1, 10, 7, 3, 2, 6, 2, 2, 3, 0, 0, 1, 0, 0]
      motorcycle: [82, 64, 36, 9, 11, 3, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      pedestrian: [493, 284, 305, 316, 243, 103, 71, 41, 20, 3, 123, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      stroller: [36, 51, 22, 20, 13, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [218, 48, 8, 4, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [132, 66, 19, 108, 60, 39, 98, 16, 2, 1, 161, 0, 1, 0, 2, 1, 1, 2, 1, 2, 0, 2, 12, 19, 23]
      truck: [181, 120, 142, 156, 100, 106, 13, 28, 5, 0, 91, 0, 0, 3, 4, 6, 19, 4, 4, 0, 3, 0, 0, 0, 0]
      wheelchair: [49, 42, 25, 11, 8, 3, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  top_spread:
    edges: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0]
    counts:
      objects: [5914, 500, 380, 181, 177, 182, 220, 313, 816, 615, 339, 201, 147, 66, 26, 20, 0, 1, 0, 0]
      background: [6851, 621, 561, 302, 246, 269, 44, 11, 15, 15, 6, 2, 5, 4, 4, 2, 1, 2, 0, 0]
      barrier: [101, 76, 88, 23, 7, 17, 5, 2, 1, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bicycle: [55, 6, 1, 3, 9, 22, 14, 9, 10, 13, 25, 15, 8, 0, 0, 0, 0, 0, 0, 0]
      bus: [389, 99, 43, 19, 17, 8, 5, 8, 12, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      car: [1507, 176, 42, 28, 43, 50, 151, 243, 726, 534, 235, 151, 117, 61, 19, 11, 0, 0, 0, 0]
      construction_vehicle: [107, 13, 6, 2, 6, 27, 13, 24, 33, 39, 43, 27, 9, 2, 7, 7, 0, 0, 0, 0]
      motorcycle: [58, 8, 1, 4, 17, 23, 16, 17, 20, 17, 18, 2, 5, 0, 0, 0, 0, 0, 0, 0]
      pedestrian: [1968, 0, 9, 12, 2, 5, 2, 2, 1, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0]
      stroller: [135, 2, 2, 1, 1, 0, 0, 1, 0, 2, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [280, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [573, 85, 68, 10, 29, 2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      truck: [622, 34, 120, 79, 46, 27, 12, 7, 10, 4, 9, 2, 7, 3, 0, 2, 0, 1, 0, 0]
      wheelchair: [119, 1, 0, 0, 0, 1, 1, 0, 3, 5, 6, 3, 0, 0, 0, 0, 0, 0, 0, 0]
  edge_fit:
    edges: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0]
    counts:
      objects: [802, 1355, 1046, 1048, 1155, 1216, 1026, 879, 705, 411, 270, 115, 33, 14, 23, 0, 0, 0, 0, 0]
      background: [495, 1120, 2064, 820, 774, 711, 664, 663, 562, 396, 209, 125, 154, 122, 68, 14, 0, 0, 0, 0]
      barrier: [7, 44, 82, 66, 48, 32, 17, 9, 7, 2, 0, 1, 1, 3, 2, 0, 0, 0, 0, 0]
      bicycle: [0, 3, 9, 11, 11, 19, 12, 9, 12, 37, 31, 19, 12, 4, 1, 0, 0, 0, 0, 0]
      bus: [140, 263, 78, 22, 23, 18, 5, 8, 5, 7, 2, 5, 4, 3, 18, 0, 0, 0, 0, 0]
      car: [276, 409, 380, 645, 747, 664, 442, 242, 141, 77, 42, 27, 2, 0, 0, 0, 0, 0, 0, 0]
      construction_vehicle: [17, 27, 33, 51, 41, 26, 45, 44, 41, 14, 13, 10, 3, 0, 0, 0, 0, 0, 0, 0]
      motorcycle: [1, 7, 4, 2, 11, 33, 23, 34, 42, 21, 20, 4, 1, 1, 2, 0, 0, 0, 0, 0]
      pedestrian: [32, 37, 29, 47, 113, 262, 353, 409, 338, 205, 130, 43, 5, 0, 0, 0, 0, 0, 0, 0]
      stroller: [2, 4, 17, 24, 34, 40, 21, 3, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [0, 3, 16, 15, 20, 32, 36, 54, 61, 28, 15, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [121, 241, 248, 79, 37, 24, 10, 4, 2, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0]
      truck: [206, 317, 149, 81, 59, 46, 31, 27, 25, 14, 17, 6, 4, 3, 0, 0, 0, 0, 0, 0]
      wheelchair: [0, 0, 1, 5, 11, 20, 31, 36, 30, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  log_length:
    edges: [-2.9957, -2.7292, -2.4627, -2.1961, -1.9296, -1.663, -1.3965, -1.13, -0.8634, -0.5969, -0.3303, -0.0638, 0.2027, 0.4693, 0.7358, 1.0023, 1.2689, 1.5354, 1.802, 2.0685, 2.335, 2.6016, 2.8681,
      3.1347, 3.4012]
    counts:
      objects: [215, 113, 51, 141, 189, 89, 206, 294, 828, 1108, 724, 482, 621, 937, 799, 451, 1280, 811, 275, 186, 267, 26, 2, 3]
      background: [1228, 406, 86, 262, 728, 471, 309, 136, 149, 178, 232, 177, 299, 636, 1109, 500, 201, 234, 253, 266, 323, 285, 127, 366]
  log_width:
    edges: [-2.9957, -2.7286, -2.4615, -2.1944, -1.9273, -1.6602, -1.393, -1.1259, -0.8588, -0.5917, -0.3246, -0.0575, 0.2096, 0.4768, 0.7439, 1.011, 1.2781, 1.5452, 1.8123, 2.0794]
    counts:
      objects: [1288, 336, 271, 353, 223, 344, 585, 923, 1078, 473, 303, 298, 602, 1803, 832, 386, 0, 0, 0]
      background: [3419, 446, 524, 667, 492, 285, 137, 111, 106, 148, 165, 459, 649, 586, 307, 142, 116, 85, 117]
  height:
    edges: [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5]
    counts:
      objects: [0, 196, 683, 1245, 1260, 1473, 778, 2313, 84, 151, 296, 421, 351, 350, 207, 290, 0, 0]
      background: [0, 26, 134, 75, 25, 19, 10, 40, 3, 2, 172, 667, 1165, 803, 1440, 4380, 0, 0]
  visible_height:
    edges: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.4, 2.6, 2.8, 3.0, 3.2, 3.4, 3.6, 3.8, 4.0, 4.2, 4.4]
    counts:
      objects: [0, 48, 318, 735, 1023, 1015, 1023, 1150, 387, 2249, 67, 85, 180, 278, 342, 317, 279, 173, 171, 258, 0, 0]
      background: [0, 6, 50, 135, 44, 22, 15, 14, 4, 39, 2, 2, 3, 301, 536, 1097, 411, 955, 1342, 3983, 0, 0]
      barrier: [0, 4, 33, 106, 168, 9, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bicycle: [0, 3, 6, 17, 28, 60, 15, 37, 24, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      bus: [0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 0, 15, 49, 150, 163, 98, 73, 42, 9, 0, 0]
      car: [0, 12, 98, 376, 451, 605, 695, 676, 237, 916, 27, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      construction_vehicle: [0, 0, 8, 18, 2, 1, 2, 11, 10, 41, 15, 12, 42, 48, 72, 44, 26, 10, 3, 0, 0, 0]
      motorcycle: [0, 0, 2, 5, 42, 45, 59, 53, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      pedestrian: [0, 3, 12, 68, 69, 91, 193, 365, 115, 1084, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0]
      stroller: [0, 0, 4, 19, 49, 70, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      traffic_cone: [0, 0, 2, 47, 167, 58, 6, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [0, 5, 145, 53, 12, 11, 0, 0, 0, 0, 0, 0, 0, 0, 7, 30, 103, 46, 109, 247, 0, 0]
      truck: [0, 21, 7, 17, 21, 0, 6, 0, 0, 208, 25, 72, 123, 181, 112, 80, 52, 44, 16, 0, 0, 0]
      wheelchair: [0, 0, 1, 7, 14, 65, 43, 8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0]
  speed:
    edges: [0.0, 0.3, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 40.0]
    counts:
      objects: [6341, 98, 618, 15, 241, 412, 487, 1026, 574, 236, 39, 11, 0]
      background: [7987, 0, 13, 12, 166, 163, 102, 150, 93, 85, 64, 47, 79]
      barrier: [309, 0, 1, 5, 2, 2, 0, 1, 0, 1, 0, 0, 0]
      bicycle: [121, 0, 0, 0, 30, 33, 6, 0, 0, 0, 0, 0, 0]
      bus: [196, 2, 2, 0, 36, 33, 21, 196, 82, 26, 7, 0, 0]
      car: [2184, 0, 3, 7, 126, 241, 335, 606, 399, 167, 21, 5, 0]
      construction_vehicle: [352, 0, 0, 0, 3, 6, 2, 1, 1, 0, 0, 0, 0]
      motorcycle: [107, 0, 0, 0, 15, 17, 21, 28, 8, 6, 4, 0, 0]
      pedestrian: [1333, 83, 586, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0]
      stroller: [128, 7, 9, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0]
      traffic_cone: [280, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
      trailer: [734, 0, 7, 3, 3, 3, 4, 6, 3, 1, 2, 2, 0]
      truck: [474, 0, 0, 0, 24, 77, 98, 187, 81, 35, 5, 4, 0]
      wheelchair: [123, 6, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
source: 'scripts/fit_shape_prior.py: 10098 object and 8961 background clusters of synth-seed101, synth-seed102, synth-seed103, synth-seed104, synth-seed109, synth-seed110, synth-seed111, synth-seed112,
  synth-seed113, synth-seed114, synth-seed115, synth-seed116, synth-seed117, synth-seed118, synth-seed119, synth-seed120, synth-seed121, synth-seed122, synth-seed123, synth-seed124, synth-seed125, synth-seed126,
  synth-seed127, synth-seed128 (--sweeps 10)'
