# A 3 x 3 x 1.5 m hall (vertices every 0.5 m) with a column in the middle and six
# Crazyflies swapping sides at two heights; protection cylinders 0.15 m x 0.4 m.
name: hall-3d
size: [7, 7, 3]
cell_size: 0.5
origin: [0.0, 0.0, 0.5]
obstacles:
  - [[3, 3, 0], [3, 3, 2]]
shape: {radius: 0.15, height: 0.4}
speed: 0.5
connectedness: 2
takeoff_height: 0.5
agents:
  - {name: cf1, start: [0, 0, 0], goal: [6, 6, 0]}
  - {name: cf2, start: [6, 6, 0], goal: [0, 0, 0]}
  - {name: cf3, start: [0, 6, 0], goal: [6, 0, 1]}
  - {name: cf4, start: [6, 0, 0], goal: [0, 6, 1]}
  - {name: cf5, start: [3, 0, 0], goal: [3, 6, 2]}
  - {name: cf6, start: [0, 3, 0], goal: [6, 3, 2]}
