# Parameters of the asoc_ugv nodes: ros2 run asoc_ugv <node> --ros-args --params-file config/asoc_ugv.yaml
# The `vehicle` block is read by every node (simulator, controller) and by the offline tools.
/**:
  ros__parameters:
    vehicle:
      # The 4-caster prototype of Khan and Spenko, Table II.
      chassis_mass: 1.98          # m_u [kg]
      chassis_inertia: 0.1450     # J [kg m^2]
      caster_mass: 7.56           # m [kg], one ASOC with its wheels
      caster_inertia: 0.1577      # J_C [kg m^2], about the caster's c.o.m.
      caster_com_offset: 0.051    # b [m], c.o.m. ahead of the wheel axle
      wheel_split: 0.285          # L_S [m]
      caster_offset: 0.1425       # L_O [m], swivel axis to wheel axle
      wheel_radius: 0.08          # r [m]
      wheel_inertia: 0.0027       # j_W [kg m^2]
      gear_ratio: 1.0             # k [-]
      caster_mount_radius: [0.415, 0.415, 0.415, 0.415]                    # L_i [m]
      caster_mount_angle: [0.0, 1.5707963267948966, 3.141592653589793, 4.71238898038469]  # t_i [rad]
