# An example clutter scene (docs/model.md §11): the paper's scenario in a street - a building wall
# behind the DL/UL users on the -y side and a lamp pole near the line of sight to the target.
# Overlay: every other setting is config/paper.yaml's (`extends`). Use:
#   maisac --config config/world_clutter.yaml evaluate D.npz --trials 50
#
# Why these values. The target is the paper's (8, 2, 0) m with xi = 1. A point scatterer's echo at
# the BS is a beta0 d^-2 (the target's with xi -> a), so its strength relative to the target's is
# a (d_BT / d_BC)^2. The wall is three patches 3 m apart along y = -6 m (a flat facade returns more
# than a pole, but a patch of it seen off-normal much less than the whole: a = 0.5 each); the pole
# is a thin metal cylinder 1.5 m to the side of the target's line of sight, weaker (a = 0.3).
# Their lags (round(l0 path / target path), l0 = 5): at the BS the pole is at lag 4 and the wall
# patches at lags 5, 6 and 6 (clipped to the grid) - the nearest patch shares the target's bin
# (5, 0 Hz), being as far as the target (8.5 m against 8.2 m) and static like it. Seen from Eve at
# (14, 0, 0) the pole falls on the target's lag 5 and the wall on 6: static clutter sits on the
# 0 Hz column of every map - the true bin's Doppler, the column the deception must overcome.
# Relative strength at the BS a (d_BT / d_BC)^2: pole 0.42, wall patches 0.47, 0.29, 0.19.
extends: paper.yaml
world:
  clutter:
    - {position_m: [6.0, 3.5, 0.0], reflectivity: 0.3}   # lamp pole beside the target's line of sight
    - {position_m: [6.0, -6.0, 0.0], reflectivity: 0.5}  # wall patch (8.5 m: the target's lag)
    - {position_m: [9.0, -6.0, 0.0], reflectivity: 0.5}  # wall patch
    - {position_m: [12.0, -6.0, 0.0], reflectivity: 0.5} # wall patch
