<mujoco model="icub_arms">
  <compiler angle="radian" />
  <option timestep="0.005" gravity="0 0 0">
    <flag contact="disable" />
  </option>
  <worldbody>
    <body name="root_link" pos="0.0 0.0 0.0" quat="1.0 0.0 0.0 0.0">
      <inertial pos="0.0248821 0.000103947 -0.0440806" quat="0.698966 0.697807 -0.1112 0.110211" mass="5.09143" diaginertia="0.0254684 0.0196552 0.0139679" />
      <geom name="root_link_box" size="0.110517 0.0945611 0.0836329" pos="0.0243198 -6.1284e-05 -0.0603839" quat="0.634948 -0.313852 0.31535 -0.631579" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
      <body name="torso_1" pos="0.0 0.027046299999999992 0.0" quat="0.5000000000000002 0.5 -0.4999999999999998 -0.5">
        <inertial pos="0.0270921 0.029148 -0.0004398" quat="0.99901 0.0379433 0.00514218 -0.0226347" mass="0.67144" diaginertia="0.000409169 0.000384587 0.00029894" />
        <geom name="torso_1_box" size="0.0471889 0.0421888 0.0332174" pos="0.0286775 0.0230403 -0.00875476" quat="0.701688 -0.0224427 -0.701999 -0.119698" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
        <body name="torso_2" pos="0.027046299809264998 0.032 -0.05734460000000001" quat="1.0 0.0 0.0 0.0">
          <inertial pos="-0.000113508 0.0361525 0.0570963" quat="0.706739 0.707474 -0.000124378 0.000167074" mass="0.425685" diaginertia="0.000829234 0.000604802 0.000436517" />
          <geom name="torso_2_box" size="0.0760965 0.0460465 0.0432845" pos="0.000832944 0.0398997 0.0545466" quat="0.527956 0.462851 0.543995 0.459457" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
          <body name="chest" pos="0.0 0.05 0.06284210000000001" quat="1.0 0.0 0.0 0.0">
            <inertial pos="0.000188619 0.073091 -0.0472381" quat="0.715214 -0.0122676 0.00447094 0.698784" mass="7.638" diaginertia="0.0440944 0.0430339 0.0260442" />
            <geom name="chest_box" size="0.140774 0.114643 0.120848" pos="-0.00189312 0.0839335 -0.0590581" quat="0.0510819 -0.699762 -0.000475198 0.712547" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
            <body name="neck_1" pos="-0.014299999809265 0.17279699999999998 0.005311800000000002" quat="1.0 0.0 0.0 0.0">
              <inertial pos="0.0143706 0.006567 -0.0063842" quat="0.653136 0.273947 -0.267243 0.653412" mass="0.125793" diaginertia="0.0100094 0.01 0.0099906" />
              <geom name="neck_1_box" size="0.0317203 0.0321473 0.0236243" pos="0.0130486 0.0127931 -0.00711815" quat="0.302353 0.952213 0.04049 -0.0152724" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
              <body name="neck_2" pos="0.014299999809265 0.009500000000000008 0.020799969999999997" quat="1.0 0.0 0.0 0.0">
                <inertial pos="-8.8573e-05 0.035225 -0.0195453" quat="0.661136 0.246639 -0.294213 0.644599" mass="0.177087" diaginertia="0.0100098 0.01 0.00999014" />
                <geom name="neck_2_box" size="0.0489288 0.0279131 0.0205095" pos="-0.000169574 0.0296211 -0.021542" quat="-0.448359 0.546342 -0.458598 0.538677" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
                <body name="head" pos="0.0 -0.022344000000000003 -0.020799969999999997" quat="1.0 0.0 0.0 0.0">
                  <inertial pos="-0.000574158 0.113511 -0.0075392" quat="0.995846 0.0892117 -0.0175278 -0.005068" mass="1.50691" diaginertia="0.00680747 0.00640004 0.00472579" />
                  <geom name="head_box" size="0.108566 0.0953833 0.0842311" pos="-0.00276607 0.115563 -0.0120163" quat="0.718168 0.0391315 -0.678705 -0.148538" type="box" contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1" />
                  <camera name="right_eye" quat="0 0 1 0" resolution="320 240" pos="-0.034 0.105047 0.0451907" fovy="57" />
                </body>
              </body>
            </body>
            <body name="r_shoulder_1" pos="-0.12001599980926501 0.09280000000000001 0.007969299999999999" quat="5.914589771160105e-17 0.2588190973560824 -1.5848098956766675e-17 0.9659258122877671">
              <inertial pos="-0.0122656 3.2e-05 -0.00321064" quat="0.923843 -0.00544345 0.382668 0.00707757" mass="0.114862" diaginertia="0.0100036 0.01 0.00999644" />
              <joint name="r_shoulder_pitch" range="-1.6667894356545847 0.17453292519943295" actuatorfrcrange="-50000 50000" damping="1" axis="-0.965925926173269 0.0 0.25881927552505174" />
              <geom name="r_shoulder_1_box" size="0.028571 0.0194755 0.0194963" pos="-0.0118792 0.000130271 -0.00305143" quat="0.707269 -0.372259 -0.534083 -0.27559" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
              <body name="r_shoulder_2" pos="-0.007580465732273667 0.0 0.014210246363868029" quat="0.7071067833497523 -0.18301273828118658 1.0084915427754915e-07 -0.6830126899023021">
                <inertial pos="-0.0214142 0.000271725 -0.0194402" quat="-0.0271128 0.922305 0.0516326 0.382037" mass="0.238162" diaginertia="0.0100103 0.01 0.00998966" />
                <joint name="r_shoulder_roll" range="0.0 2.8064894372068823" actuatorfrcrange="-50000 50000" damping="1" axis="-0.258819 -2.0285226262510233e-17 -0.965926" />
                <geom name="r_shoulder_2_box" size="0.0422503 0.0433284 0.0300914" pos="-0.0178564 -0.00158859 -0.0198562" quat="0.55708 -0.541688 0.421913 0.467146" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                <body name="r_shoulder_3" pos="-0.025346071323150046 2.3275042730641626e-07 -0.0053876480645656255" quat="0.9914448671512494 -0.12607858111228137 -9.789460392491123e-09 0.033782640278038886">
                  <inertial pos="-0.0267621 -7e-06 0.0146999" quat="0.00233749 0.92387 0.00387844 0.38268" mass="0.35913" diaginertia="0.0100494 0.01 0.00995056" />
                  <joint name="r_shoulder_yaw" range="-0.6457718232379019 1.3962634015954636" actuatorfrcrange="-50000 50000" damping="1" axis="0.9659258438815126 -2.220446049250313e-16 -0.2588189794466167" />
                  <geom name="r_shoulder_3_box" size="0.0417256 0.0300707 0.0252387" pos="-0.0260296 4.0527e-05 0.0122138" quat="0.646057 0.628253 0.312233 -0.300699" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                  <body name="r_upper_arm" pos="-0.05089730176650909 0.0 0.029167029620599215" quat="0.793353319601871 0.0 -0.6087614559716239 0.0">
                    <inertial pos="-0.006087 0.000126 0.0293121" quat="0.699228 -0.138877 -0.135102 0.688143" mass="0.745104" diaginertia="0.000668512 0.000600751 0.000508005" />
                    <geom name="r_upper_arm_box" size="0.0725578 0.0552595 0.040402" pos="-0.0188916 0.000909872 0.0284945" quat="0.563266 -0.541969 0.453304 0.428388" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                    <body name="r_elbow_1" pos="0.0 -0.022499900000000003 0.07925999999999998" quat="0.793353319601871 0.0 0.6087614559716239 0.0">
                      <inertial pos="-0.00673913 0.0188019 -0.00465769" quat="0.889627 0.287374 0.352074 0.0449803" mass="0.267903" diaginertia="0.0100112 0.0100037 0.00998517" />
                      <joint name="r_elbow" range="0.2617993877991494 1.8500490071139892" actuatorfrcrange="-50000 50000" damping="1" axis="2.220446049250313e-16 1.0000000000000002 0.0" />
                      <geom name="r_elbow_1_box" size="0.0379032 0.0304991 0.0211918" pos="-0.00845761 0.0232543 -0.00539879" quat="0.079827 0.965884 -0.230314 0.0874688" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                      <body name="r_forearm" pos="-0.0384624299026574 0.022499900000000017 -0.0052231681940338075" quat="1.0 0.0 0.0 0.0">
                        <inertial pos="-0.0404391 -0.000328 0.00532733" quat="0.380022 0.595027 0.594184 0.385319" mass="0.6347" diaginertia="0.000672292 0.000601594 0.000322074" />
                        <geom name="r_forearm_box" size="0.0724858 0.0431275 0.0369974" pos="-0.0426842 -0.000406689 0.0069412" quat="0.69941 0.696244 0.114619 -0.113723" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                        <body name="r_wrist_1" pos="-0.1035052088730253 7.000000000020878e-06 0.02519770299355497" quat="1.0 0.0 0.0 0.0">
                          <inertial pos="0.000986102 -0.001176 0.00410133" quat="0.920531 -0.046124 0.381345 0.0712175" mass="0.0362615" diaginertia="0.010001 0.01 0.00999904" />
                          <geom name="r_wrist_1_box" size="0.021095 0.0134839 0.0100751" pos="0.00062287 -0.00308252 0.0024095" quat="-0.00846466 -0.611448 0.0123184 0.791144" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                          <body name="r_hand" pos="0.0006341064996442103 -0.0194999 0.002366518317509704" quat="1.0 0.0 0.0 0.0">
                            <inertial pos="-0.0646682 0.0056002 0.0226813" quat="-0.112385 0.892031 0.231018 0.37186" mass="0.248289" diaginertia="0.0100407 0.010002 0.00995729" />
                            <geom name="r_index" size="0.008 0.022" pos="-0.107809 0.00142359 0.0553287" quat="0.584874 0.0542618 0.809307 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                            <geom name="r_hand_box" size="0.0690666 0.0487005 0.0250934" pos="-0.0472043 0.00352105 0.0424788" quat="0.467344 0.620244 0.452686 -0.438135" type="box" contype="0" conaffinity="0" rgba="0.85 0.55 0.35 1" />
                            <site name="r_index_tip" pos="-0.136209886 0.003327768 0.06480405" rgba="1 0 0 1" />
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="l_shoulder_1" pos="0.12001600019073501 0.09280000000000001 0.007969299999999999" quat="1.0 0.0 0.0 0.0">
              <inertial pos="-0.008985 -3.3e-05 -0.0088998" quat="-0.00583024 0.923837 0.00758142 0.382666" mass="0.114882" diaginertia="0.0100036 0.01 0.00999644" />
              <joint name="l_shoulder_pitch" range="-1.6667894356545847 0.17453292519943295" actuatorfrcrange="-50000 50000" damping="1" axis="0.965926 0.0 0.258819" />
              <geom name="l_shoulder_1_box" size="0.0285306 0.0194746 0.0194951" pos="-0.00916884 -0.000105684 -0.00867632" quat="0.689898 0.395231 0.528231 -0.298004" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
              <body name="l_shoulder_2" pos="-0.013671000000000016 0.0 0.0085204" quat="0.7071067790233359 0.18301264198814443 2.7755575615628914e-17 -0.6830127201829865">
                <inertial pos="0.0214746 0.000268958 -0.0194107" quat="0.922885 0.0218391 0.382274 -0.0409077" mass="0.238162" diaginertia="0.010013 0.01 0.00998696" />
                <joint name="l_shoulder_roll" range="0.0 2.8064894372068823" actuatorfrcrange="-50000 50000" damping="1" axis="-0.258819 2.0285226262510233e-17 0.965926" />
                <geom name="l_shoulder_2_box" size="0.0431793 0.0440366 0.0300105" pos="0.0156612 -0.000140725 -0.0196388" quat="0.569363 0.57012 -0.421184 0.416405" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                <body name="l_shoulder_3" pos="0.025314346831209797 1.1163643820477631e-07 -0.0054006165626487995" quat="0.9914448671512494 -0.12607858111228137 9.789460392491123e-09 -0.033782640278038886">
                  <inertial pos="0.0267984 -1.6e-05 0.0146957" quat="0.923877 -0.00165731 0.382682 -0.00186016" mass="0.35913" diaginertia="0.0100496 0.01 0.00995042" />
                  <joint name="l_shoulder_yaw" range="-0.6457718232379019 1.3962634015954636" actuatorfrcrange="-50000 50000" damping="1" axis="0.9659258438815126 2.220446049250313e-16 0.2588189794466167" />
                  <geom name="l_shoulder_3_box" size="0.0409536 0.0314334 0.026202" pos="0.0246971 -0.000439749 0.0112666" quat="0.606069 -0.716332 -0.250094 -0.238753" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                  <body name="l_upper_arm" pos="0.05093014324520106 0.0 0.029175829465900395" quat="2.2473870458912753e-16 0.6087614559716239 -1.7244808540980266e-16 0.7933533196018712">
                    <inertial pos="-0.006121 -0.000189 0.0293684" quat="0.677786 -0.137858 -0.136451 0.709212" mass="0.746799" diaginertia="0.000670999 0.000602619 0.000508174" />
                    <geom name="l_upper_arm_box" size="0.0725929 0.0552682 0.0403519" pos="-0.0189119 -0.000763481 0.0284799" quat="0.429699 0.451177 -0.54417 0.561852" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                    <body name="l_elbow_1" pos="0.0 0.03399989999999997 0.07925999999999998" quat="4.8578880172167934e-17 -0.6087614559716239 -3.727588842499658e-17 -0.7933533196018712">
                      <inertial pos="0.00673913 0.0303019 -0.00465769" quat="-0.287465 0.889618 -0.0449192 0.35203" mass="0.267903" diaginertia="0.0100112 0.0100037 0.00998517" />
                      <joint name="l_elbow" range="0.2617993877991494 1.8500490071139892" actuatorfrcrange="-50000 50000" damping="1" axis="2.220446049250313e-16 -1.0000000000000002 0.0" />
                      <geom name="l_elbow_1_box" size="0.0376464 0.0307273 0.0213163" pos="0.0100018 0.0345135 -0.00553635" quat="0.038414 0.97955 0.179056 -0.0833388" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                      <body name="l_forearm" pos="0.03846242990265739 0.03399990000000003 -0.0052231681940338075" quat="1.0 0.0 0.0 0.0">
                        <inertial pos="0.0404512 -0.000686 0.00532363" quat="0.589221 0.393032 0.373008 0.599341" mass="0.636185" diaginertia="0.000674371 0.000605037 0.000323383" />
                        <geom name="l_forearm_box" size="0.0725913 0.0431283 0.0370471" pos="0.0427794 -0.00172108 0.0069871" quat="0.694019 -0.701534 -0.115652 -0.113194" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                        <body name="l_wrist_1" pos="0.10342756317919133 7.000000000020878e-06 0.025487480746719426" quat="1.0 0.0 0.0 0.0">
                          <inertial pos="-0.000981314 -0.001178 0.00408346" quat="0.0459991 0.920546 -0.0710737 0.381351" mass="0.0362152" diaginertia="0.010001 0.01 0.00999904" />
                          <geom name="l_wrist_1_box" size="0.0210662 0.013583 0.00999989" pos="-0.000580186 -0.00301143 0.00234277" quat="0.602716 0.0129198 -0.797594 0.0202717" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                          <body name="l_hand" pos="-0.0006341064996442103 -0.0194999 0.0023665183175097023" quat="1.0 0.0 0.0 0.0">
                            <inertial pos="0.064768 0.0056304 0.0226602" quat="0.893006 0.114436 0.372673 -0.224856" mass="0.247806" diaginertia="0.0100411 0.0100025 0.00995639" />
                            <geom name="l_index" size="0.008 0.022" pos="0.107905 0.00251797 0.0545634" quat="0.585259 0.0256779 -0.81044 0" type="capsule" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                            <geom name="l_hand_box" size="0.0695417 0.0487636 0.0255489" pos="0.0468127 0.00245143 0.0427591" quat="0.456071 0.626698 -0.462151 0.430888" type="box" contype="0" conaffinity="0" rgba="0.35 0.55 0.85 1" />
                            <site name="l_index_tip" pos="0.136364143 0.003419667 0.064011702" rgba="1 0 0 1" />
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="r_shoulder_pitch_vel" joint="r_shoulder_pitch" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="r_shoulder_roll_vel" joint="r_shoulder_roll" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="r_shoulder_yaw_vel" joint="r_shoulder_yaw" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="r_elbow_vel" joint="r_elbow" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="l_shoulder_pitch_vel" joint="l_shoulder_pitch" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="l_shoulder_roll_vel" joint="l_shoulder_roll" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="l_shoulder_yaw_vel" joint="l_shoulder_yaw" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
    <general name="l_elbow_vel" joint="l_elbow" ctrlrange="-1 1" ctrllimited="true" input="vel" biastype="affine" gainprm="5" biasprm="0 0 -5" />
  </actuator>
</mujoco>
