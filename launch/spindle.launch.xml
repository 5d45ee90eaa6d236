<?xml version="1.0"?>
<!--
  A spindle with two bearings: one bearing_monitor per bearing, each in its own
  namespace (/spindle/front, /spindle/rear) with the shared params file, and the
  simulated rig feeding each when rig:=true.

    ros2 launch acbb_ros spindle.launch.xml rig:=true

  Python frontend with the same arguments: spindle.launch.py.
-->
<launch>
  <arg name="params_file" default="$(find-pkg-share acbb_ros)/config/monitor.yaml"/>
  <arg name="rig" default="false"/>

  <include file="$(find-pkg-share acbb_ros)/launch/monitor.launch.xml">
    <arg name="namespace" value="/spindle/front"/>
    <arg name="params_file" value="$(var params_file)"/>
    <arg name="rig" value="$(var rig)"/>
  </include>
  <include file="$(find-pkg-share acbb_ros)/launch/monitor.launch.xml">
    <arg name="namespace" value="/spindle/rear"/>
    <arg name="params_file" value="$(var params_file)"/>
    <arg name="rig" value="$(var rig)"/>
  </include>
</launch>
