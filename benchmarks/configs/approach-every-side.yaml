# The antipodal sampler proposing approaches from every side of its closing axis, not only the camera's (as a
# generator trained on objects in free space does): the grasps stage 10's orientation filter is there to remove.
# selgrasp ablation --objects all --trials 20 --generators antipodal --workers 2 \
#   --config benchmarks/configs/approach-every-side.yaml --out benchmarks/results/every-side
generator:
  max_approach_spread: 3.141592653589793
