"""Every method on the same frames (Tables 1-3): the baselines, the coarse pseudo-labels
and the model, scored by :mod:`..eval`'s metrics. Above ``eval/``, which only measures."""
