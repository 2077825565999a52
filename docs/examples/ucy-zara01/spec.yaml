# The robot crosses the zara01 hall while UCY's recorded people walk through it.
# From the repository root:
#   testbed drive --config docs/examples/ucy-zara01/spec.yaml --out results/ucy-zara01
world: docs/examples/ucy-zara01/world.yaml
route: crossing
actors:
  radius_m: 0.3
  replay:
    - file: ../shared/data/people/ucy-crowds_zara01.txt
      columns: eth_ucy          # frame id x y; 0.04 s a frame (frame_period_s)
      offset_m: [1.0, 1.0]      # the file's origin in the world (m)
      yaw_rad: 0.0
      time_offset_s: -20.0      # start 20 s into the recording
      time_scale: 1.0
recovery:
  continue_after_contact: true
