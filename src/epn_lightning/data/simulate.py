"""Moved to `epn_lightning.sim.simulate`; `python -m epn_lightning.data.simulate` still runs it."""

from epn_lightning.sim.simulate import main

if __name__ == "__main__":
    main()
