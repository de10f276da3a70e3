"""The PBL labeling pipeline: proposals -> views in the cameras -> masks -> pruning -> names -> BEV."""
