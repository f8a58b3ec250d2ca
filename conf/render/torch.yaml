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
# poses per internal chunk (bigger batches are split). On the CPU (numba) path, 2-core box, office scene, 64 poses a
# call, 1 thread: 10.4-11.4 ms/frame for 1, 4, 8 or 16 (noise; 2 threads 7-10). On CUDA raise it.
max_batch: 4
cpu_compositor: numba   # CPU projection, binning, compositing: numba loops (each pixel stops once opaque) or torch (the
                        # vectorised reference; CUDA uses it)
