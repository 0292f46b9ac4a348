"""Pure environments: aod (active object detection over an AVD view graph), germs (wrist rotations)."""
