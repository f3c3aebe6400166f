"""ScenarioNet (MetaDrive ScenarioDescription) pickles: safe loading, decoding, writing."""

from flowplan.data.scenarionet.decode import WindowConfig, decode_scenarionet
from flowplan.data.scenarionet.reader import pickle_files, read_pickle

__all__ = ["WindowConfig", "decode_scenarionet", "pickle_files", "read_pickle"]
