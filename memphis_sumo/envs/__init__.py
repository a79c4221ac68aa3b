"""Gymnasium environments: the track env, its batched version, the traffic env; rendering."""
