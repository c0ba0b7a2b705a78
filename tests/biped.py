"""The small biped the rig tests build on (one copy, for tests/ and tests/ops/): facing -Y, Z up,
metres; name -> (parent, head, tail)."""

BIPED = {
    "hips": (None, (0, 0, 1.0), (0, 0, 1.1)),
    "spine": ("hips", (0, 0, 1.1), (0, 0, 1.4)),
    "head": ("spine", (0, 0, 1.4), (0, 0, 1.7)),
    "upper_arm.R": ("spine", (-0.2, 0, 1.4), (-0.45, 0, 1.2)),
    "forearm.R": ("upper_arm.R", (-0.45, 0, 1.2), (-0.65, 0, 1.0)),
    "hand.R": ("forearm.R", (-0.65, 0, 1.0), (-0.72, 0, 0.92)),
    "thigh.L": ("hips", (0.1, 0, 1.0), (0.1, 0, 0.55)),
    "shin.L": ("thigh.L", (0.1, 0, 0.55), (0.1, 0, 0.1)),
    "foot.L": ("shin.L", (0.1, 0, 0.1), (0.1, -0.12, 0.03)),
    "toe.L": ("foot.L", (0.1, -0.12, 0.03), (0.1, -0.2, 0.03)),
    "thigh.R": ("hips", (-0.1, 0, 1.0), (-0.1, 0, 0.55)),
    "shin.R": ("thigh.R", (-0.1, 0, 0.55), (-0.1, 0, 0.1)),
    "foot.R": ("shin.R", (-0.1, 0, 0.1), (-0.1, -0.12, 0.03)),
    "toe.R": ("foot.R", (-0.1, -0.12, 0.03), (-0.1, -0.2, 0.03)),
}
