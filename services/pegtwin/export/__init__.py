"""Export a recorded game to the interchange formats: glTF 2.0 binary (avatar, board, pegs, one animation) and BVH."""
