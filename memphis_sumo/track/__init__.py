"""Net -> drivable mask raster, geo-transform (SUMO metres <-> pixels), circuits."""
