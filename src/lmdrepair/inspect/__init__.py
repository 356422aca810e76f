"""Stage 2: visual scanning, stitching, spatial map, localization, ToF scan plans."""
