"""The methods ``bench`` runs, by name (no imports: the command line lists them)."""

# Scene flow: ego motion only, the training-free baselines, the model (raw and with the
# rigid refinement).
FLOW_METHODS = (
    "ego",
    "nsfp",
    "icpflow",
    "semanticflow",
    "semanticflow_rigid",
    "semanticflow_gated",
    "semanticflow_verified",
)
# Moving-object instances: the coarse pseudo-labels, the clustering baselines, the
# model's instances and the paper's argmax decoding.
SEG_METHODS = ("coarse", "dbscan", "ward", "semanticflow", "semanticflow_argmax")
