name: warehouse
bounds: [0.0, 0.0, 40.4, 33.8]
wall_height_m: 2.0
obstacles:
- center: [20.2, 0.1]
  size: [40.4, 0.2]
  yaw: 0.0
  kind: wall
- center: [20.2, 33.7]
  size: [40.4, 0.2]
  yaw: 0.0
  kind: wall
- center: [0.1, 16.9]
  size: [0.2, 33.4]
  yaw: 0.0
  kind: wall
- center: [40.3, 16.9]
  size: [0.2, 33.4]
  yaw: 0.0
  kind: wall
- center: [20.2, 5.8]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [20.2, 9.5]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [20.2, 13.2]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [20.2, 16.9]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [20.2, 20.6]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [20.2, 24.3]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [20.2, 28.0]
  size: [24.0, 1.2]
  yaw: 0.0
  kind: shelf
- center: [35.15, 24.05]
  size: [1.2, 0.8]
  yaw: 1.905802
  kind: pallet
- center: [35.35, 12.25]
  size: [1.2, 0.8]
  yaw: 2.291781
  kind: pallet
- center: [33.85, 5.05]
  size: [1.2, 0.8]
  yaw: 1.707848
  kind: pallet
- center: [6.25, 17.15]
  size: [1.2, 0.8]
  yaw: 2.937617
  kind: pallet
- center: [4.85, 21.05]
  size: [1.2, 0.8]
  yaw: 2.56308
  kind: pallet
- center: [5.65, 8.65]
  size: [1.2, 0.8]
  yaw: 0.008603
  kind: pallet
- center: [5.25, 12.15]
  size: [1.2, 0.8]
  yaw: 2.693615
  kind: pallet
- center: [7.45, 4.65]
  size: [1.2, 0.8]
  yaw: 0.105512
  kind: pallet
- center: [6.25, 23.95]
  size: [1.2, 0.8]
  yaw: 2.29228
  kind: pallet
- center: [35.65, 27.25]
  size: [1.2, 0.8]
  yaw: 0.551838
  kind: pallet
- center: [35.35, 18.05]
  size: [1.2, 0.8]
  yaw: 2.711757
  kind: pallet
- center: [34.15, 28.75]
  size: [1.2, 0.8]
  yaw: 1.701051
  kind: pallet
- center: [14.45, 4.45]
  size: [0.45, 0.51]
  yaw: 0.724584
  kind: clutter
- center: [19.95, 32.45]
  size: [0.31, 0.36]
  yaw: 0.16343
  kind: clutter
- center: [12.25, 4.25]
  size: [0.64, 0.62]
  yaw: 1.270937
  kind: clutter
- center: [19.25, 1.25]
  size: [0.61, 0.49]
  yaw: 0.623647
  kind: clutter
- center: [12.15, 32.75]
  size: [0.8, 0.79]
  yaw: 0.285109
  kind: clutter
- center: [17.45, 32.75]
  size: [0.64, 0.63]
  yaw: 1.823168
  kind: clutter
- center: [21.15, 0.95]
  size: [0.64, 0.49]
  yaw: 0.938382
  kind: clutter
- center: [11.75, 0.95]
  size: [0.37, 0.66]
  yaw: 2.111134
  kind: clutter
- center: [14.45, 29.55]
  size: [0.56, 0.46]
  yaw: 0.626796
  kind: clutter
- center: [17.35, 4.35]
  size: [0.54, 0.74]
  yaw: 2.959736
  kind: clutter
- center: [9.45, 29.45]
  size: [0.77, 0.48]
  yaw: 1.147027
  kind: clutter
- center: [8.55, 1.15]
  size: [0.59, 0.46]
  yaw: 0.331423
  kind: clutter
- center: [14.05, 32.75]
  size: [0.6, 0.47]
  yaw: 1.976402
  kind: clutter
- center: [25.25, 4.45]
  size: [0.5, 0.75]
  yaw: 2.912742
  kind: clutter
- center: [29.05, 32.75]
  size: [0.41, 0.61]
  yaw: 1.383486
  kind: clutter
- center: [15.25, 32.55]
  size: [0.34, 0.72]
  yaw: 2.998934
  kind: clutter
waypoints:
  sw_corner: [2.7, 2.7, 0.0]
  south_mid: [20.2, 2.7, 0.0]
  se_corner: [37.7, 2.7, 1.570796]
  east_mid: [37.7, 16.9, 1.570796]
  ne_corner: [37.7, 31.1, 3.141592]
  north_mid: [20.2, 31.1, 3.141592]
  nw_corner: [2.7, 31.1, -1.570796]
  west_mid: [2.7, 16.9, -1.570796]
  aisle_1_w: [7.2, 7.65, 0.0]
  aisle_1_e: [33.2, 7.65, 3.141592]
  aisle_2_w: [7.2, 11.35, 0.0]
  aisle_2_e: [33.2, 11.35, 3.141592]
  aisle_3_w: [7.2, 15.05, 0.0]
  aisle_3_e: [33.2, 15.05, 3.141592]
  aisle_4_w: [7.2, 18.75, 0.0]
  aisle_4_e: [33.2, 18.75, 3.141592]
  aisle_5_w: [7.2, 22.45, 0.0]
  aisle_5_e: [33.2, 22.45, 3.141592]
  aisle_6_w: [7.2, 26.15, 0.0]
  aisle_6_e: [33.2, 26.15, 3.141592]
routes:
  tour: [sw_corner, aisle_1_w, aisle_1_e, aisle_2_e, aisle_2_w, aisle_3_w, aisle_3_e, aisle_4_e, aisle_4_w,
    aisle_5_w, aisle_5_e, aisle_6_e, aisle_6_w, nw_corner, north_mid]
  perimeter: [sw_corner, south_mid, se_corner, east_mid, ne_corner, north_mid, nw_corner, west_mid, sw_corner]
pairs:
- [aisle_1_w, aisle_1_e]
- [aisle_2_w, aisle_2_e]
- [aisle_3_w, aisle_3_e]
- [aisle_4_w, aisle_4_e]
- [aisle_5_w, aisle_5_e]
- [aisle_6_w, aisle_6_e]
- [west_mid, east_mid]
- [sw_corner, ne_corner]
- [south_mid, north_mid]
regions:
  aisle_1: [8.2, 6.4, 32.2, 8.9]
  aisle_2: [8.2, 10.1, 32.2, 12.6]
  aisle_3: [8.2, 13.8, 32.2, 16.3]
  aisle_4: [8.2, 17.5, 32.2, 20.0]
  aisle_5: [8.2, 21.2, 32.2, 23.7]
  aisle_6: [8.2, 24.9, 32.2, 27.4]
meta:
  generator: warehouse
  params: {aisles: 6, aisle_width: 2.5, shelf_length: 24.0, shelf_depth: 1.2, end_area_length: 8.0, side_passage_width: 5.0,
    pallets: 12, clutter: 16, seed: 0}
