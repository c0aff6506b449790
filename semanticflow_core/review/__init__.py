"""Where the pseudo-labels or the predictions fail most: each frame's errors found
(:mod:`.kinds`, from :mod:`.frame`'s inputs), scored and ranked (:mod:`.report`), over a
scene (:mod:`.scene`). Above ``coarse/`` and ``eval/``, whose metrics it uses."""
