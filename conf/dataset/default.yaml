# Zarr dataset layout (singer_core.data.DatasetParams).
control_hz: 20.0        # Hz; sample rate of every array (the control rate)
window_s: 2.0           # s; one window = one Zarr chunk along time (40 samples at 20 Hz)
window_steps: null      # samples per window; null derives it from window_s * control_hz
shard_windows: 25       # windows per Zarr shard of the light arrays (image and semantic: one file per window)
compression_level: 5    # Blosc zstd level 0..9
image_height: 72        # pixels (rows of image and semantic)
image_width: 128        # pixels (columns)
