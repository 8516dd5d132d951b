"""What a relocalization may be, shared by vision (which gates its fixes), dead reckoning (which
widens the gate as it drifts) and the simulator's truth-localized robot."""

MAX_PRIOR_JUMP_M = 1.0  # a pose this far from the caller's predicted pose is rejected
