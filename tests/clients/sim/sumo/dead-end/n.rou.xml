<routes>
  <vType id="car" accel="2.6" decel="4.5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.5" maxSpeed="16"/>
  <vType id="ego" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0" maxSpeed="20"/>
  <route id="full" edges="e0 e1 e2 e3 e4 e5"/>
  <route id="side" edges="side1 e1 e2 e3 e4 e5"/>
  <route id="late" edges="e4 e5"/>
  <vehicle id="s1car" type="car" route="side" depart="0" departPos="100" departSpeed="10"/>
  <vehicle id="ahead4" type="car" route="late" depart="0" departPos="120" departSpeed="0">
    <stop lane="e4_0" endPos="120" duration="100000"/>
  </vehicle>
  <vehicle id="ego" type="ego" route="full" depart="3" departPos="5" departSpeed="12"/>
</routes>
