# Dense CRF refinement (Krähenbühl & Koltun) of the upsampled segmenter output.
#   crf.backend=fast|pydensecrf  crf.iterations=0..5  crf.bilateral_srgb=...
# A parameter file written by task=crf_search loads with crf=<name> (see README: "CRF parameters").
backend: fast            # fast: PyTorch permutohedral lattice (CPU or GPU); pydensecrf: the C++ reference
iterations: 5            # mean-field iterations I; 0 = the upsampled network output unchanged
gaussian_sxy: 3.0        # spatial (smoothness) kernel width, pixels
gaussian_compat: 3.0     # its Potts weight (0 = no spatial term)
bilateral_sxy: 80.0      # appearance kernel: spatial width, pixels
bilateral_srgb: 13.0     # appearance kernel: colour width, 0..255 units
bilateral_compat: 10.0   # its Potts weight (0 = no appearance term)
device: ${device}        # for the fast backend: cpu | cuda | auto
threads: null            # fast backend's torch CPU threads (null = torch's); 1 is faster on a busy machine
downsample: 2            # fast backend: iterations before the last on every 2nd pixel (1 = all on every pixel)

fast:
  _target_: semmap.refine.fast.FastDenseCRF
  iterations: ${crf.iterations}
  gaussian_sxy: ${crf.gaussian_sxy}
  gaussian_compat: ${crf.gaussian_compat}
  bilateral_sxy: ${crf.bilateral_sxy}
  bilateral_srgb: ${crf.bilateral_srgb}
  bilateral_compat: ${crf.bilateral_compat}
  device: ${crf.device}
  threads: ${crf.threads}
  downsample: ${crf.downsample}
pydensecrf:
  _target_: semmap.refine.reference.PyDenseCRF
  iterations: ${crf.iterations}
  gaussian_sxy: ${crf.gaussian_sxy}
  gaussian_compat: ${crf.gaussian_compat}
  bilateral_sxy: ${crf.bilateral_sxy}
  bilateral_srgb: ${crf.bilateral_srgb}
  bilateral_compat: ${crf.bilateral_compat}
# the refiner of crf.backend: instantiate(cfg.crf.refiner) -> refine(probs (C,H,W), rgb (H,W,3) uint8) -> probs
refiner: ${crf.${crf.backend}}
