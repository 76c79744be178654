"""The SUMO generator of the bundled SIMULATED recordings (never on the train / eval path):
`simulate` runs SUMO and `writers` turns its output into the raw highD and NGSIM formats."""
