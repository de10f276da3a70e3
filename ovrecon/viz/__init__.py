"""Seeing the labels: figures of keyframes (`ovrecon show`, evaluate's report, notebooks) and the browser viewer.

Nothing here is imported by ``label``, ``reconstruct`` or ``distill``; OpenCV draws the figures
(a core dependency), matplotlib the score curves and viser the viewer, both from the ``viz``
extra (``pip install -c constraints.txt -e '.[viz]'``), imported inside the functions that
need them.

- `ovrecon.viz.figures`: one keyframe's figure (six cameras in their rig positions and a BEV
  panel), drawn from a run directory through the public readers, and the score curves.
- `ovrecon.viz.viewer`: the viser scene of one run or reconstruction (`ovrecon view`).
- `ovrecon.viz.browser`: a headless Chromium over the DevTools protocol, for screenshots.
"""
