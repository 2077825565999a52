# An open hall sized to UCY's zara01 scene (tracks span 15.6 m x 12.8 m), walled, with
# two pillars where nobody walks; the tracks are placed 1 m in from the walls (offset_m in
# spec.yaml). The robot crosses the street the people walk along, south to north.
name: ucy_zara01
bounds: [0.0, 0.0, 18.0, 15.0]
wall_height_m: 2.0
obstacles:
- {center: [9.0, 0.1], size: [18.0, 0.2], yaw: 0.0, kind: wall}
- {center: [9.0, 14.9], size: [18.0, 0.2], yaw: 0.0, kind: wall}
- {center: [0.1, 7.5], size: [0.2, 14.6], yaw: 0.0, kind: wall}
- {center: [17.9, 7.5], size: [0.2, 14.6], yaw: 0.0, kind: wall}
- {center: [4.0, 11.5], size: [0.6, 0.6], yaw: 0.0, kind: clutter}
- {center: [16.0, 13.0], size: [0.6, 0.6], yaw: 0.0, kind: clutter}
waypoints:
  south: [6.0, 1.2, 1.5708]
  north: [6.0, 13.6, 1.5708]
routes:
  crossing: [south, north]
