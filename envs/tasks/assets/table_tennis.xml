<!-- mp3rl Table Tennis scene (paper D.5): a table, the WAM (wam_table_tennis.xml) hanging upside down behind the
     robot's end of the table with a racket (table_tennis_racket.xml), and a ball.

     Physics as in the authors' model (fancy_gym envs/mujoco/table_tennis/assets/xml: table_tennis_env.xml,
     include_table.xml, include_target_ball.xml, shared.xml; docs/deviations.md 4.5):
     Frame: x along the table (the robot's half is x > 0, the opponent's half x < 0, the net at x = 0), z up, the floor
     at z = 0. Table: 2.74 x 1.525 m, playing surface at z = 0.77 m (theirs; ITTF: 0.76 m), 2 cm top; net 0.1525 m
     high above the surface, 2 cm thick, 1.83 m wide (their 0.915 m half width). Robot mount at (2.1, 0, 2.0) m
     rotated by pi about y (the arm hangs down; shoulder at z = 1.654 m), as in the authors' model.
     Ball: radius 0.025 m, 0.1 kg, on three slide joints x, y, z (no rotation; their "tar_x/y/z"), condim 4 with
     friction 0.1, solref (0.1, 0.03), solimp (0.9, 0.95, 0.001, 0.5, 2) and priority 1, so its contact parameters
     hold against table, net, racket, arm and floor. A bounce on the table keeps about 85 % of the horizontal speed
     and about 94 % of the vertical one (measured: tests/envs/test_table_tennis.py). Unlike theirs, the ball body
     sits at the origin, so its joint positions are world coordinates (theirs are 0.1 m below: their start z 1.75
     is z = 1.85 m here).
     Physics: 0.002 s, Euler (their default); the env steps it 4 times per action (dt = 0.008 s). Motors: torque =
     gear * ctrl, ctrl in [-1, 1], gears 150, 125, 40, 60, 5, 5, 2 N m (the authors'); joint damping per joint (the
     authors').
     Contact filter: table, net, floor and ball contype 1; the ball's conaffinity 3 also admits the arm and the racket
     (contype 2, conaffinity 0), which touch nothing else. -->
<mujoco model="table_tennis">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 -9.81" integrator="Euler"/>
  <visual><map znear="0.01"/></visual>
  <asset>
    <model name="wam_tool" file="table_tennis_racket.xml"/>
  </asset>
  <default>
    <default class="wam_link">
      <geom contype="2" conaffinity="0"/>
    </default>
    <default class="wam_j1"><joint damping="1.98"/></default>
    <default class="wam_j2"><joint damping="0.55"/></default>
    <default class="wam_j3"><joint damping="1.65"/></default>
    <default class="wam_j4"><joint damping="0.88"/></default>
    <default class="wam_j5"><joint damping="0.55"/></default>
    <default class="wam_j6"><joint damping="0.11"/></default>
    <default class="wam_j7"><joint damping="0.11"/></default>
  </default>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="6 4 0.1" rgba="0.3 0.35 0.3 1" contype="1" conaffinity="1"/>
    <geom name="table" type="box" pos="0 0 0.76" size="1.37 0.7625 0.01" rgba="0.1 0.2 0.5 1"
          contype="1" conaffinity="1"/>
    <geom name="net" type="box" pos="0 0 0.84625" size="0.01 0.915 0.07625" rgba="0.9 0.9 0.9 0.6"
          contype="1" conaffinity="1"/>
    <geom name="table_leg_1" type="cylinder" fromto="1.2 0.6 0 1.2 0.6 0.75" size="0.03" contype="0" conaffinity="0"/>
    <geom name="table_leg_2" type="cylinder" fromto="1.2 -0.6 0 1.2 -0.6 0.75" size="0.03" contype="0" conaffinity="0"/>
    <geom name="table_leg_3" type="cylinder" fromto="-1.2 0.6 0 -1.2 0.6 0.75" size="0.03" contype="0" conaffinity="0"/>
    <geom name="table_leg_4" type="cylinder" fromto="-1.2 -0.6 0 -1.2 -0.6 0.75" size="0.03" contype="0"
          conaffinity="0"/>
    <site name="goal" pos="-0.6 0 0.771" size="0.03 0.001" type="cylinder" rgba="0 1 0 0.7"/>
    <body name="wam_mount" pos="2.1 0 2.0" quat="0 0 1 0">
      <include file="wam_table_tennis.xml"/>
    </body>
    <body name="ball">
      <joint name="ball_x" type="slide" axis="1 0 0"/>
      <joint name="ball_y" type="slide" axis="0 1 0"/>
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="0.025" mass="0.1" priority="1" condim="4" friction="0.1 0.1 0.1"
            solref="0.1 0.03" solimp="0.9 0.95 0.001 0.5 2" contype="1" conaffinity="3" rgba="1 0.6 0 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="wam/m1" joint="wam/j1" gear="150" ctrlrange="-1 1"/>
    <motor name="wam/m2" joint="wam/j2" gear="125" ctrlrange="-1 1"/>
    <motor name="wam/m3" joint="wam/j3" gear="40" ctrlrange="-1 1"/>
    <motor name="wam/m4" joint="wam/j4" gear="60" ctrlrange="-1 1"/>
    <motor name="wam/m5" joint="wam/j5" gear="5" ctrlrange="-1 1"/>
    <motor name="wam/m6" joint="wam/j6" gear="5" ctrlrange="-1 1"/>
    <motor name="wam/m7" joint="wam/j7" gear="2" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
