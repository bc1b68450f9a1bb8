"""The engine's option names in one place, for the command line, the batch settings and the window to
offer and check without importing the engine (`simplify.quadric` alone adds about 0.2 s to a command's
start, `-X importtime`)."""

METHODS = ("quadric", "shortest-edge")  # the default first
PLACEMENTS = ("optimal", "quadric", "vertex")  # where the quadric method's kept vertices go
