import os

# headless figures (the env's human render mode and the plotting scripts)
os.environ.setdefault("MPLBACKEND", "Agg")
