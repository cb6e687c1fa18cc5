"""The scene: the box catalogs, the source pile drawn from one and dropped, and the MJCF
composed from `assets/` parts (`compose`). Imports `cell.config`, never the episode."""
