<?xml version="1.0"?>
<!--
  One bearing: bearing_monitor in its namespace with a params file, optionally the
  simulated rig beside it (rig:=true) as its input.

    ros2 launch acbb_ros monitor.launch.xml namespace:=/spindle/front
    ros2 launch acbb_ros monitor.launch.xml rig:=true
    ros2 launch acbb_ros monitor.launch.xml managed:=true   (lifecycle variant, unconfigured)

  Python frontend with the same arguments: monitor.launch.py.
-->
<launch>
  <arg name="namespace" default="/spindle/front" description="namespace of this bearing's topics"/>
  <arg name="params_file" default="$(find-pkg-share acbb_ros)/config/monitor.yaml"
       description="bearing_monitor parameters (top key /** or bearing_monitor)"/>
  <arg name="rig" default="false" description="also start the simulated rig bearing_rig"/>
  <arg name="rig_params_file" default="$(find-pkg-share acbb_ros)/config/rig.yaml"
       description="bearing_rig parameters"/>
  <arg name="use_sim_time" default="false" description="follow /clock (bag replay)"/>
  <arg name="managed" default="false" description="start bearing_monitor_managed instead"/>

  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="acbb_ros" exec="bearing_monitor" name="bearing_monitor" output="screen"
          unless="$(var managed)">
      <param from="$(var params_file)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
    <node pkg="acbb_ros" exec="bearing_monitor_managed" name="bearing_monitor" output="screen"
          if="$(var managed)">
      <param from="$(var params_file)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
    <node pkg="acbb_ros" exec="bearing_rig" name="bearing_rig" output="screen"
          if="$(var rig)">
      <param from="$(var rig_params_file)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
  </group>
</launch>
