<routes>
  <!-- A T-junction: a car from the side road merges onto the main road ahead of the ego and
       drives on slower; the junction is an entry point of the ego's route (a vehicle may
       appear there at any time). -->
  <vType id="car" accel="2.6" decel="4.5" emergencyDecel="8" sigma="0.5" length="4.5"
         minGap="2.5" maxSpeed="16"/>
  <vType id="slow" accel="2.0" decel="4.5" emergencyDecel="8" sigma="0.5" length="4.5"
         minGap="2.5" maxSpeed="8"/>
  <vType id="ego" accel="3" decel="5" emergencyDecel="8" sigma="0" length="4.5" minGap="2.0"
         maxSpeed="20"/>
  <route id="main" edges="main-in main-out"/>
  <route id="merging" edges="side main-out"/>
  <vehicle id="merger" type="slow" route="merging" depart="0" departPos="120" departSpeed="8"/>
  <vehicle id="ego" type="ego" route="main" depart="0" departPos="10" departSpeed="12"/>
  <vehicle id="follower" type="car" route="main" depart="3" departPos="0" departSpeed="12"/>
</routes>
