<!-- mp3rl table tennis racket, attached at the WAM flange (wam_table_tennis.xml) as model asset "wam_tool" of
     table_tennis.xml. The authors' paddle (fancy_gym include_barrett_wam_7dof_right.xml, body "EE" 0.26 m past the
     wrist centre): a round blade of radius 0.075 m and 10 mm thickness ("blade", the authors' "bat") whose face
     normal is the flange's x axis, a 5 mm back layer of radius 0.0749 m offset 2.6 mm along -x ("back", their
     "bat_back"), and a 0.1 m handle ending 0.03 m before the blade centre ("handle", their "wam/paddle_handle").
     Masses from MuJoCo's default density 1000 kg/m^3 as in their model: 0.1767 + 0.0881 + 0.02 = 0.285 kg.
     Site "center" is the racket centre p_r of paper D.5 (their "wam/paddle_center"). -->
<mujoco model="table_tennis_racket">
  <worldbody>
    <body name="tool" pos="0 0 0.06">
      <geom name="blade" type="cylinder" pos="0 0 0.2" quat="0.70710678 0 0.70710678 0" size="0.075 0.005"
            rgba="0.8 0.1 0.1 1" contype="2" conaffinity="0"/>
      <geom name="back" type="cylinder" pos="-0.0026 0 0.2" quat="0.70710678 0 0.70710678 0" size="0.0749 0.0025"
            rgba="0.1 0.1 0.1 1" contype="2" conaffinity="0"/>
      <geom name="handle" type="box" pos="0 0 0.12" size="0.005 0.01 0.05" rgba="0.6 0.4 0.2 1"
            contype="2" conaffinity="0"/>
      <site name="center" pos="0 0 0.2" size="0.005"/>
    </body>
  </worldbody>
</mujoco>
