"""The paper's Section IV: a mobile robot with omnidirectional wheels, two granularities."""
