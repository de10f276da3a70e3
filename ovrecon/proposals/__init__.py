"""Class-agnostic 3D proposals: imported boxes or the LiDAR clustering fallback.

    from ovrecon.proposals import ClusterConfig, propose_sample, propose_scene
    proposals = propose_sample(sample, ClusterConfig(nsweeps=10))        # list[Proposal], ego frame
    propose_scene(scene, RunDirectory("runs/x"), boxes="union.pkl")      # writes proposals/<sample>.json

Heavy imports (Open3D, scikit-learn) happen only when clustering runs.
"""

from ovrecon.proposals.cluster import propose_from_points, propose_sample
from ovrecon.proposals.config import ClusterConfig
from ovrecon.proposals.model import Proposal, ProposalSet, read_proposals, write_proposals
from ovrecon.proposals.scene import propose_scene

__all__ = [
    "ClusterConfig", "Proposal", "ProposalSet", "propose_from_points", "propose_sample", "propose_scene",
    "read_proposals", "write_proposals",
]
