# CLIPSeg on rendered RGB (singer_core.perception.PerceptionParams + clipseg.CLIPSegParams): `perception=clipseg`.
# Weights are never downloaded at run time: get CIDAS/clipseg-rd64-refined once on a machine with internet,
#   huggingface-cli download CIDAS/clipseg-rd64-refined --local-dir models/clipseg-rd64-refined
# and copy the folder here (or point perception.clipseg.weights at it).
backend: clipseg
normalizer: max     # running max over the flight, as the semantic field and runtime.normalizer_mode (they must agree)
eps: 1.0e-6         # floor of the normaliser's denominator (a flat first frame maps to 0, not NaN)
rate_hz: 12.0       # perception rate on board (reference hardware)
data_at_rate: false # true: data generation perceives at rate_hz as well and holds the frame in between, as on board
clipseg:
  weights: models/clipseg-rd64-refined  # checkpoint folder in Hugging Face layout (relative to the working directory)
  engine: torch       # torch | onnx (onnxruntime session of `singer perception export`)
  onnx: ""            # exported model; "" = <paths.artifacts>/perception/clipseg.onnx
  onnx_dtype: auto    # auto (float16 with device=cuda, float32 on CPU) | float32 | float16
  score: sigmoid      # sigmoid of the logits (in (0, 1), so the running max works) | logits (mostly negative:
                      # pair with normalizer=minmax and runtime.normalizer_mode=minmax)
  render_scale: 5     # RGB rendered at 5 x the policy camera = 640x360 (the reference camera); CLIPSeg sees 352x352
  batch_size: 64      # frames per model call
  opset: 17
  parity_batch: 4     # frames in the export's parity check (plus batch 1: the batch axis is dynamic)
  parity_tol: 1.0e-3      # max |onnx - torch| logit for a float32 export
  parity_tol_fp16: 5.0e-2 # the same for float16 (onnxruntime fp16 vs PyTorch fp16 on the GPU)
