<routes>
  <!-- The paper's road: a crest 50 m ahead of the ego's start (visibility.json), a vehicle
       standing past it with its rear at 70 m (front at 74.5 m: lane positions are fronts). -->
  <vType id="car" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0"
         maxSpeed="20"/>
  <route id="r" edges="road"/>
  <vehicle id="stopped" type="car" route="r" depart="0" departPos="84.5" departSpeed="0">
    <stop lane="road_0" endPos="84.5" duration="100000"/>
  </vehicle>
  <vehicle id="ego" type="car" route="r" depart="0" departPos="10" departSpeed="14"/>
</routes>
