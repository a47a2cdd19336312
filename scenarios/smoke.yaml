# Smoke scene for the experiment pipeline: two easy targets, well apart.
simulation_duration: 2.0
random_seed: 11
objects:
  - name: tomato_soup_can
    model: tomato_soup_can
    X_WO: {translation: [0.55, 0.10, 0.0005]}
  - name: sugar_box
    model: sugar_box
    X_WO: {translation: [0.58, -0.10, 0.0005], rotation: !Rpy {deg: [0, 0, 90]}}
targets: [tomato_soup_can, sugar_box]
cameras:
  - config:
      name: camera0
      focal: !FocalLength {x: 615.0, y: 615.0}
      center_x: 319.5
      center_y: 239.5
      z_near: 0.2
      z_far: 2.5
      clipping_near: 0.05
      clipping_far: 5.0
      depth: true
      label: true
    look_at: {eye: [1.35, 0.05, 0.52], target: [0.58, 0.04, 0.02]}
    depth_noise: {sigma: 0.001, clip: 0.005}
