<routes>
  <vType id="car" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0" maxSpeed="20"/>
  <route id="r" edges="e1 e2"/>
  <route id="r2" edges="e2"/>
  <vehicle id="stopped" type="car" route="r2" depart="0" departPos="15" departSpeed="0">
    <stop lane="e2_0" endPos="15" duration="100000"/>
  </vehicle>
  <vehicle id="ego" type="car" route="r" depart="0" departPos="10" departSpeed="15"/>
</routes>
