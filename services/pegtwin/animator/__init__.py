"""The animator: plan segments in, skeleton poses out, and the checker that proves the stream true to the game."""
