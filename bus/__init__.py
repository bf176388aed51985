"""The bus: topic names, message contract and codecs, session configuration, and the node abstraction."""
