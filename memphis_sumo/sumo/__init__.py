"""Everything that touches SUMO: locating it, building networks, OSM, and the run-time backends."""
