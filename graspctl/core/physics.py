"""Physical constants the planners and checks share."""

GRAVITY_M_S2 = 9.81  # standard gravity, for weights from masses and masses a force holds
