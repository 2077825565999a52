name: corridor
bounds: [0.0, 0.0, 40.4, 14.4]
wall_height_m: 2.0
obstacles:
- center: [20.2, 0.1]
  size: [40.4, 0.2]
  yaw: 0.0
  kind: wall
- center: [20.2, 14.3]
  size: [40.4, 0.2]
  yaw: 0.0
  kind: wall
- center: [0.1, 7.2]
  size: [0.2, 14.0]
  yaw: 0.0
  kind: wall
- center: [40.3, 7.2]
  size: [0.2, 14.0]
  yaw: 0.0
  kind: wall
- center: [20.2, 1.7]
  size: [24.0, 3.0]
  yaw: 0.0
  kind: wall
- center: [20.2, 12.7]
  size: [24.0, 3.0]
  yaw: 0.0
  kind: wall
- center: [13.825, 7.2]
  size: [11.25, 4.0]
  yaw: 0.0
  kind: wall
- center: [26.575, 7.2]
  size: [11.25, 4.0]
  yaw: 0.0
  kind: wall
- center: [6.95, 7.25]
  size: [1.14, 0.77]
  yaw: 1.707848
  kind: clutter
- center: [2.65, 9.55]
  size: [0.54, 0.52]
  yaw: 2.937617
  kind: clutter
- center: [4.05, 12.85]
  size: [1.31, 1.41]
  yaw: 2.56308
  kind: clutter
- center: [35.15, 11.15]
  size: [0.5, 1.36]
  yaw: 0.941573
  kind: clutter
- center: [36.15, 1.25]
  size: [0.53, 1.23]
  yaw: 1.327911
  kind: clutter
- center: [38.45, 7.65]
  size: [0.68, 1.36]
  yaw: 0.088969
  kind: clutter
waypoints:
  west_room: [4.2, 7.2, 0.0]
  east_room: [36.2, 7.2, 3.141592]
  corridor_1_w: [7.2, 4.2, 0.0]
  corridor_1_e: [33.2, 4.2, 3.141592]
  corridor_2_w: [7.2, 10.2, 0.0]
  corridor_2_e: [33.2, 10.2, 3.141592]
  junction_1_1: [20.2, 4.2, 1.570796]
  junction_2_1: [20.2, 10.2, -1.570796]
routes:
  tour: [west_room, corridor_1_w, corridor_1_e, east_room, corridor_2_e, corridor_2_w, west_room]
  passages: [corridor_1_w, junction_1_1, junction_2_1, corridor_2_e]
pairs:
- [corridor_1_w, corridor_1_e]
- [corridor_2_w, corridor_2_e]
- [west_room, east_room]
- [corridor_1_w, corridor_2_e]
regions:
  corridor_1: [8.2, 3.2, 32.2, 5.2]
  corridor_2: [8.2, 9.2, 32.2, 11.2]
meta:
  generator: corridor
  params: {corridors: 2, corridor_length: 24.0, corridor_width: 2.0, corridor_spacing: 6.0, passages: 1,
    passage_width: 1.5, room_length: 8.0, room_margin: 3.0, room_boxes: 3, seed: 0}
