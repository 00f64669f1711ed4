<routes>
  <vType id="car" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0" maxSpeed="20"/>
  <route id="r" edges="e1 e2"/>
  <vehicle id="blocker" type="car" route="r" depart="0" departPos="150" departSpeed="5"/>
  <vehicle id="ego" type="car" route="r" depart="0" departPos="10" departSpeed="12"/>
</routes>
