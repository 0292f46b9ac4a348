"""The six AVD moves: names, order (the index used everywhere), inverses."""

import numpy as np

# Order of the move axis of every table (ViewGraph.next[:, a], Q-values, masks).
MOVES = ("rotate_cw", "rotate_ccw", "left", "right", "forward", "backward")
ROTATE_CW, ROTATE_CCW, LEFT, RIGHT, FORWARD, BACKWARD = range(6)
NUM_MOVES = len(MOVES)

# INVERSE[a] undoes a (GMES's rule against reciprocating moves).
INVERSE = np.array([ROTATE_CCW, ROTATE_CW, RIGHT, LEFT, BACKWARD, FORWARD], dtype=np.int32)

# Field names of the same moves in image_structs.mat.
MAT_FIELDS = ("rotate_cw", "rotate_ccw", "translate_left", "translate_right",
              "translate_forward", "translate_backward")
