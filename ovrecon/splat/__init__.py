"""BAGS: BEV-aware 3D Gaussian splatting (torch; gsplat on CUDA). Imports torch lazily in submodules."""
