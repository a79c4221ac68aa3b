"""Reports: plots, GIF/MP4 of episodes, comparison tables."""
