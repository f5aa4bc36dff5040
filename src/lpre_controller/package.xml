<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpre_controller</name>
  <!-- The one place the version is written: setup.py reads it, __init__.py must match. -->
  <version>0.1.0</version>
  <description>
    MPC, PID, LQR and open-loop valve commands of the LPRE start-up SIL bench and
    the controller node.
  </description>
  <maintainer email="lpre-sil-bench@example.com">LPRE SIL bench team</maintainer>
  <license>TBD</license>

  <!-- Python-only dependencies without a rosdep key (casadi, daqp, ...) come from
       requirements.lock at the repository root. -->
  <exec_depend>lpre_plant</exec_depend>
  <exec_depend>lpre_preproc</exec_depend>  <!-- campaigns and scripts build references -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
