<?xml version='1.0' encoding='UTF-8'?>
<!--
  PlotJuggler layout for one bearing_monitor (/spindle/front): the fault verdict and
  indicator, matched vs predicted BPFO, ball 3's contact forces and two stiffness terms.
  PlotJuggler names JointState values by their names: /<topic>/<name>/position.
    plotjuggler -l config/layouts/plotjuggler_bearing.xml
-->
<root>
  <tabbed_widget name="Main Window" parent="main_window">
    <Tab containers="1" tab_name="bearing">
      <Container>
        <DockSplitter orientation="-" sizes="0.25;0.25;0.25;0.25" count="4">
          <DockArea name="verdict">
            <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
              <range left="0" right="1" top="2.1" bottom="-0.1"/>
              <limitY/>
              <curve name="/spindle/front/fault/level/position" color="#d62728"/>
              <curve name="/spindle/front/fault/indicator/position" color="#1f77b4"/>
              <curve name="/spindle/front/fault/fault_type/position" color="#9467bd"/>
            </plot>
          </DockArea>
          <DockArea name="hypotheses">
            <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
              <range left="0" right="1" top="1" bottom="0"/>
              <limitY/>
              <curve name="/spindle/front/fault/indicator_outer_race/position" color="#d62728"/>
              <curve name="/spindle/front/fault/indicator_inner_race/position" color="#9467bd"/>
              <curve name="/spindle/front/fault/indicator_rolling_element/position" color="#8c564b"/>
              <curve name="/spindle/front/fault/indicator_shaft/position" color="#7f7f7f"/>
            </plot>
          </DockArea>
          <DockArea name="BPFO">
            <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
              <range left="0" right="1" top="1" bottom="0"/>
              <limitY/>
              <curve name="/spindle/front/fault/predicted_frequency_hz/position" color="#2ca02c"/>
              <curve name="/spindle/front/fault/matched_frequency_hz/position" color="#ff7f0e"/>
            </plot>
          </DockArea>
          <DockArea name="predictions">
            <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
              <range left="0" right="1" top="1" bottom="0"/>
              <limitY/>
              <curve name="/spindle/front/ball_states/ball_03/force_outer/position" color="#9467bd"/>
              <curve name="/spindle/front/ball_states/ball_03/force_inner/position" color="#8c564b"/>
              <curve name="/spindle/front/stiffness/k_z_z/position" color="#17becf"/>
            </plot>
          </DockArea>
        </DockSplitter>
      </Container>
    </Tab>
    <currentTabIndex index="0"/>
  </tabbed_widget>
  <use_relative_time_offset enabled="1"/>
  <Plugins>
    <plugin ID="ROS2 Topic Subscriber">
      <use_header_stamp value="true"/>
      <discard_large_arrays value="true"/>
      <max_array_size value="500"/>
      <selected_topics>
        <topic name="/spindle/front/fault"/>
        <topic name="/spindle/front/ball_states"/>
        <topic name="/spindle/front/stiffness"/>
      </selected_topics>
    </plugin>
  </Plugins>
  <customMathEquations/>
  <snippets/>
</root>
