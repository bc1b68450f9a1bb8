"""Mesh simplification: quadric edge collapse (default) and the original shortest-edge method."""
