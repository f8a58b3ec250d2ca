# RenderParams for the project's own torch splatting (CPU or CUDA; device is the root `device` key).
backend: torch
tile_size: 4            # px; small tiles waste fewest pixel evaluations on small CPU images
eps2d: 0.3              # px^2 low-pass added to each 2D covariance (3DGS/gsplat)
alpha_min: 0.00392156862745098  # 1/255: a Gaussian fainter than this at a pixel is skipped there
alpha_max: 0.999        # per-Gaussian alpha clamp (gsplat 1.5's value; INRIA 3DGS uses 0.99)
transmittance_min: 0.0001  # a pixel stops before its transmittance would fall to this
radius_sigma: 3.33      # max footprint half-extent in sigmas (sqrt(2 ln 255), as gsplat)
near_plane: 0.05        # m; Gaussians nearer than max(camera.near, near_plane) are culled
background: [0.0, 0.0, 0.0]  # rgb behind the splats
# poses per internal chunk (bigger batches are split). 4 is fastest for the CPU (numba) path on the 2-core box,
# office scene, 64 poses a call: 14.0 ms/frame on 1 thread (16: 16.3) and 8.8 on 2 (16: 10.1). On CUDA raise it.
max_batch: 4
cpu_compositor: numba   # CPU compositing: numba (stops each pixel once opaque) or torch (dense reference; CUDA uses it)
