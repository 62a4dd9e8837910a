"""Commands on one run or log: certify, replay, identify, select and the live introspection."""
