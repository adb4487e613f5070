"""The application: scenario files, runs, outputs, plots, replay, compare, capacity,
retime and sweeps (each command's command-line part is in :mod:`masterhelper.cli`)."""
