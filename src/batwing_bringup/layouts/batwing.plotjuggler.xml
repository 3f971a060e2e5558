<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout of the batwing topics (live through its ROS 2 streamer, or a bag: File ->
     Load data -> bag_0.mcap, then Layout -> Load this file). Series are topic/field paths as
     PlotJuggler's ROS 2 parser names them. Return maps: PlotJuggler plots time series, so the
     maps' per-peak statistics are shown over time and the twin's tip path as an XY plot; the
     peak n / n+1 maps themselves are in the Foxglove layout and the offline report. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="currents" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.4;0.3;0.3" count="3">
     <DockArea name="low-pass currents, rig and twin [A]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="10" top="1" bottom="0"/>
       <limitY/>
       <curve name="/batwing/analysis/lowpass/rig/upstroke_filtered_a" color="#1f77b4"/>
       <curve name="/batwing/analysis/lowpass/rig/downstroke_filtered_a" color="#d62728"/>
       <curve name="/batwing/analysis/lowpass/twin/upstroke_filtered_a" color="#aec7e8"/>
       <curve name="/batwing/analysis/lowpass/twin/downstroke_filtered_a" color="#ff9896"/>
      </plot>
     </DockArea>
     <DockArea name="raw currents [A]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="10" top="1" bottom="0"/>
       <limitY/>
       <curve name="/batwing/motor_currents/upstroke_raw_a" color="#1f77b4"/>
       <curve name="/batwing/motor_currents/downstroke_raw_a" color="#d62728"/>
       <curve name="/batwing/sim/motor_currents/upstroke_raw_a" color="#aec7e8"/>
       <curve name="/batwing/sim/motor_currents/downstroke_raw_a" color="#ff9896"/>
      </plot>
     </DockArea>
     <DockArea name="rig status">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="10" top="1" bottom="0"/>
       <limitY/>
       <curve name="/batwing/rig_status/commanded_frequency_hz" color="#2ca02c"/>
       <curve name="/batwing/rig_status/measured_frequency_hz" color="#9467bd"/>
       <curve name="/batwing/rig_status/motor_duty" color="#8c564b"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="return maps and wing" containers="1">
   <Container>
    <DockSplitter orientation="|" sizes="0.5;0.5" count="2">
     <DockSplitter orientation="-" sizes="0.5;0.5" count="2">
      <DockArea name="return maps: mean and spread of the recent peaks [A]">
       <plot style="Dots" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="10" top="1" bottom="0"/>
        <limitY/>
        <curve name="/batwing/analysis/return_map/mean" color="#1f77b4"/>
        <curve name="/batwing/analysis/return_map/spread" color="#ff7f0e"/>
       </plot>
      </DockArea>
      <DockArea name="rig against twin per cycle">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="10" top="1" bottom="0"/>
        <limitY/>
        <curve name="/batwing/analysis/comparison/amplitude_ratio" color="#17becf"/>
        <curve name="/batwing/analysis/comparison/phase_lag_rad" color="#bcbd22"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockSplitter orientation="-" sizes="0.5;0.5" count="2">
      <DockArea name="twin's hand tip, z against y [m]">
       <plot style="Lines" mode="XYPlot" flip_x="false" flip_y="false">
        <range left="-0.2" right="0.2" top="0.2" bottom="-0.2"/>
        <limitY/>
        <curve name="tip y-z" curve_x="/batwing/sim/tip/point/y" curve_y="/batwing/sim/tip/point/z" color="#e377c2"/>
       </plot>
      </DockArea>
      <DockArea name="twin's joint angles [rad]">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="10" top="1" bottom="-1"/>
        <limitY/>
        <curve name="/batwing/sim/wing_state/q[0]" color="#1f77b4"/>
        <curve name="/batwing/sim/wing_state/q[1]" color="#ff7f0e"/>
        <curve name="/batwing/sim/wing_state/q[2]" color="#2ca02c"/>
        <curve name="/batwing/sim/wing_state/q[3]" color="#d62728"/>
       </plot>
      </DockArea>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="ROS2 Topic Subscriber">
   <selected_topics>
    <topic name="/batwing/motor_currents"/>
    <topic name="/batwing/sim/motor_currents"/>
    <topic name="/batwing/analysis/lowpass/rig"/>
    <topic name="/batwing/analysis/lowpass/twin"/>
    <topic name="/batwing/analysis/return_map"/>
    <topic name="/batwing/analysis/comparison"/>
    <topic name="/batwing/rig_status"/>
    <topic name="/batwing/sim/tip"/>
    <topic name="/batwing/sim/wing_state"/>
   </selected_topics>
  </plugin>
 </Plugins>
</root>
