# An example of your own vehicle: three ASOCs 120 degrees apart, otherwise Table II's constants.
# Use it with any node or tool:   run_demo --params config/three_caster.yaml
#   simulator --ros-args --params-file config/three_caster.yaml     (controller, viewer: the same)
#   reproduce --params config/three_caster.yaml
# Every node reads the `vehicle` block. Units are SI; angles are in radians, not degrees.
# Caster i sits at L_i (cos t_i, sin t_i) in base_link (x forward, y left); the lists need one
# entry per caster, and their length is the number of casters n (>= 2).
/**:
  ros__parameters:
    vehicle:
      chassis_mass: 1.98          # m_u [kg], the body without its casters
      chassis_inertia: 0.1450     # J [kg m^2], the body about its vertical axis
      caster_mass: 7.56           # m [kg], one ASOC with its wheels
      caster_inertia: 0.1577      # J_C [kg m^2], about the caster's c.o.m.
      caster_com_offset: 0.051    # b [m], c.o.m. ahead of the wheel axle
      wheel_split: 0.285          # L_S [m], between a caster's two wheels
      caster_offset: 0.1425       # L_O [m], swivel axis to wheel axle
      wheel_radius: 0.08          # r [m]
      wheel_inertia: 0.0027       # j_W [kg m^2]
      gear_ratio: 1.0             # k [-]
      caster_mount_radius: [0.415, 0.415, 0.415]                             # L_i [m], one per caster
      caster_mount_angle: [0.0, 2.0943951023931953, 4.1887902047863905]    # t_i [rad]: 0, 2 pi/3, 4 pi/3 (0, 120, 240 deg)
