# Demo: a Franka Panda at a table with eight household objects in clutter, a bin,
# and one tripod RGB-D camera (RealSense-like, 640x480) facing the table.
# Run:  pickplace run scenarios/demo.yaml --record out/demo.html   (picks the targets below)
# Units: metres, degrees (rotations), seconds. World origin: the Panda base on the table top.
simulation_duration: 2.0
random_seed: 7
plant_config:
  time_step: 0.002
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: sap
robot:
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  initial_hand_width: 0.08
table:
  size: [1.4, 1.6, 0.05]
  center_xy: [0.35, 0.0]
  top_z: 0.0
bin:
  X_WB:
    translation: [0.2, -0.5, 0.0]
objects:
  - name: cracker_box
    model: cracker_box
    X_WO: {translation: [0.62, 0.22, 0.0005], rotation: !Rpy {deg: [0, 0, 90]}}
  - name: sugar_box
    model: sugar_box
    X_WO: {translation: [0.45, 0.20, 0.0005]}
  - name: tomato_soup_can
    model: tomato_soup_can
    X_WO: {translation: [0.48, 0.06, 0.0005]}
  - name: mustard_bottle
    model: mustard_bottle
    X_WO: {translation: [0.62, 0.04, 0.0005], rotation: !Rpy {deg: [0, 0, 30]}}
  - name: potted_meat_can
    model: potted_meat_can
    X_WO: {translation: [0.50, -0.10, 0.0005], rotation: !Rpy {deg: [0, 0, -20]}}
  - name: mug
    model: mug
    X_WO: {translation: [0.66, -0.12, 0.0005], rotation: !Rpy {deg: [0, 0, 0]}}
  - name: banana
    model: banana
    X_WO: {translation: [0.38, -0.02, 0.0005], rotation: !Rpy {deg: [0, 0, 80]}}
  - name: apple
    model: apple
    X_WO: {translation: [0.78, 0.10, 0.0005]}
# `pickplace run` picks these into the bin, in this order (at most two attempts each).
targets: [tomato_soup_can, banana, potted_meat_can, apple]
cameras:
  - config:
      name: camera0
      width: 640
      height: 480
      # RealSense D435-like colour/depth intrinsics [pixels].
      focal: !FocalLength {x: 615.0, y: 615.0}
      center_x: 319.5
      center_y: 239.5
      z_near: 0.2
      z_far: 2.5
      clipping_near: 0.05
      clipping_far: 5.0
      rgb: true
      depth: true
      label: true
    look_at:
      eye: [1.30, 0.05, 0.62]
      target: [0.58, 0.04, 0.02]
    depth_noise:
      sigma: 0.001
      clip: 0.005
visualization:
  publish_period: 0.02
  publish_contacts: false
  publish_proximity: false
  publish_inertia: false
