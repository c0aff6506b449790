"""The methods ``bench`` runs, by name (no imports: the command line lists them)."""

# Scene flow: ego motion only, the training-free baselines, the model (raw, with the
# rigid refinement, gated, and with the walkers measured over the sequence).
FLOW_METHODS = (
    "ego",
    "nsfp",
    "icpflow",
    "semanticflow",
    "semanticflow_rigid",
    "semanticflow_gated",
    "semanticflow_verified",
    "semanticflow_walkers",
)
# Moving-object instances: the coarse pseudo-labels, the clustering baselines, the
# model's instances (alone and with the walkers) and the paper's argmax decoding.
SEG_METHODS = (
    "coarse",
    "dbscan",
    "ward",
    "semanticflow",
    "semanticflow_walkers",
    "semanticflow_argmax",
)
