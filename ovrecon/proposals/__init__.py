"""Class-agnostic 3D proposals: imported boxes or the LiDAR clustering fallback.

    from ovrecon.proposals import ClusterConfig, propose_sample, propose_scene, propose_scene_boxes
    by_token = propose_scene_boxes(scene.samples).proposals  # tracked, amodal: {token: [Proposal]}
    proposals = propose_sample(sample, ClusterConfig())      # one keyframe alone: visible footprints only
    propose_scene(scene, RunDirectory("runs/x"), boxes="union.pkl")      # writes proposals/<sample>.json

Heavy imports (Open3D, scikit-learn) happen only when clustering runs.
"""

from ovrecon.proposals.cluster import propose_from_points, propose_sample
from ovrecon.proposals.complete import propose_scene_boxes
from ovrecon.proposals.config import ClusterConfig
from ovrecon.proposals.model import Proposal, ProposalSet, read_proposals, write_proposals
from ovrecon.proposals.scene import propose_scene

__all__ = [
    "ClusterConfig", "Proposal", "ProposalSet", "propose_from_points", "propose_sample", "propose_scene",
    "propose_scene_boxes", "read_proposals", "write_proposals",
]
