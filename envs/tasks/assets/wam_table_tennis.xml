<!-- mp3rl 7-DoF Barrett WAM for table tennis (included by table_tennis.xml inside the mount body): the kinematics
     and collision geoms of wam.xml (the WAM's published standard Denavit-Hartenberg parameters, see there), with the
     inertial parameters, joint ranges and (absent) armature of the authors' table-tennis WAM (fancy_gym
     envs/mujoco/table_tennis/assets/xml/include_barrett_wam_7dof_right.xml and table_tennis_utils.py):

       link        mass (kg)  (the authors' body name)
       1           5          shoulder_yaw_link
       2           3.87494    shoulder_pitch_link
       3           2.20228    upper_arm_link
       4           0.500168   forearm_link
       5           1.05376    wrist_yaw_link
       6           0.517974   wrist_pitch_link
       7           0.0828613  wrist_palm_link

     Each <inertial> (centre of mass, principal axes, diagonal inertia) is theirs, in the same body frame except
     link 5: the authors' wrist_yaw frame sits 0.3 m further along joint 5's axis than wam/link5's (the joint axis
     is the same line), so its centre of mass gains z + 0.3 here. Geoms carry no mass (the inertials override them).
     Joint ranges: joints 1-4 and 6 the published limits; joint 5 [-4.8, 1.3] and joint 7 [-2.2, 2.2]
     (table_tennis_utils.jnt_pos_low / high). No armature (the authors' model has none).

     The including scene defines the default classes wam_j1..wam_j7 (joint damping), wam_link (collision filter of
     the arm geoms) and the model asset "wam_tool" (the racket) attached at the flange, 0.06 m past the wrist centre
     along link 7's z axis. -->
<mujocoinclude>
  <geom name="wam/base_geom" class="wam_link" type="cylinder" fromto="0 0 0 0 0 0.14" size="0.1"
        rgba="0.3 0.3 0.3 1"/>
  <body name="wam/link1" pos="0 0 0.346">
    <joint name="wam/j1" class="wam_j1" axis="0 0 1" range="-2.6 2.6"/>
    <inertial pos="-0.00443422 -0.00066489 -0.128904" quat="0.69566 0.716713 -0.0354863 0.0334839" mass="5" diaginertia="0.135089 0.113095 0.0904426"/>
    <geom name="wam/link1_geom" class="wam_link" type="cylinder" fromto="0 0 -0.2 0 0 -0.02" size="0.09"
          rgba="0.8 0.8 0.8 1"/>
    <body name="wam/link2" quat="0.70710678 -0.70710678 0 0">
      <joint name="wam/j2" class="wam_j2" axis="0 0 1" range="-2.0 2.0"/>
      <inertial pos="-0.00236981 -0.0154211 0.0310561" quat="0.961794 0.273112 -0.0169316 0.00866592" mass="3.87494" diaginertia="0.0214195 0.0167127 0.0126452"/>
      <geom name="wam/link2_geom" class="wam_link" type="sphere" size="0.08" rgba="0.8 0.8 0.8 1"/>
      <body name="wam/link3" quat="0.70710678 0.70710678 0 0">
        <joint name="wam/j3" class="wam_j3" axis="0 0 1" range="-2.8 2.8"/>
        <inertial pos="0.00683259 3.309e-005 0.392492" quat="0.647136 0.0170822 0.0143038 0.762049" mass="2.20228" diaginertia="0.0592718 0.0592207 0.00313419"/>
        <geom name="wam/link3_geom" class="wam_link" type="capsule" fromto="0 0 0.08 0.045 0 0.5" size="0.045"
              rgba="0.1 0.45 0.8 1"/>
        <body name="wam/link4" pos="0.045 0 0.55" quat="0.70710678 -0.70710678 0 0">
          <joint name="wam/j4" class="wam_j4" axis="0 0 1" range="-0.9 3.1"/>
          <inertial pos="-0.0400149 -0.142717 -0.00022942" quat="0.704281 0.706326 0.0180333 0.0690353" mass="0.500168" diaginertia="0.0151047 0.0148285 0.00275805"/>
          <!-- The forearm tube turns with the elbow (link 4); joint 5 turns about the tube's axis at the wrist. -->
          <geom name="wam/elbow_geom" class="wam_link" type="sphere" size="0.05" rgba="0.8 0.8 0.8 1"/>
          <geom name="wam/link4_geom" class="wam_link" type="capsule" fromto="-0.045 -0.06 0 -0.045 -0.25 0"
                size="0.04" rgba="0.1 0.45 0.8 1"/>
          <body name="wam/link5" pos="-0.045 0 0" quat="0.70710678 0.70710678 0 0">
            <joint name="wam/j5" class="wam_j5" axis="0 0 1" range="-4.8 1.3"/>
            <inertial pos="8.921e-005 0.00435824 0.29488783" quat="0.630602 0.776093 0.00401969 -0.002372" mass="1.05376" diaginertia="0.000555168 0.00046317 0.000234072"/>
            <geom name="wam/link5_geom" class="wam_link" type="cylinder" fromto="0 0 0.26 0 0 0.29" size="0.04"
                  rgba="0.8 0.8 0.8 1"/>
            <body name="wam/link6" pos="0 0 0.3" quat="0.70710678 -0.70710678 0 0">
              <joint name="wam/j6" class="wam_j6" axis="0 0 1" range="-1.6 1.6"/>
              <inertial pos="-0.00012262 -0.0246834 -0.0170319" quat="0.630602 0.776093 0.00401969 -0.002372" mass="0.517974" diaginertia="0.000555168 0.00046317 0.000234072"/>
              <geom name="wam/link6_geom" class="wam_link" type="sphere" size="0.04"
                    rgba="0.9 0.5 0.3 1"/>
              <body name="wam/link7" quat="0.70710678 0.70710678 0 0">
                <joint name="wam/j7" class="wam_j7" axis="0 0 1" range="-2.2 2.2"/>
                <inertial pos="0 0 0.055" quat="0.707107 0 0 0.707107" mass="0.0828613" diaginertia="0.00020683 0.00010859 0.00010851"/>
                <geom name="wam/link7_geom" class="wam_link" type="cylinder" fromto="0 0 0.02 0 0 0.06" size="0.035"
                      rgba="0.8 0.8 0.8 1"/>
                <site name="wam/flange" pos="0 0 0.06" size="0.01"/>
                <attach model="wam_tool" body="tool" prefix="tool/"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujocoinclude>
