<connections>
  <connection from="e2" to="e3" fromLane="1" toLane="0"/>
  <connection from="e2" to="e3" fromLane="0" toLane="0"/>
  <connection from="e0" to="e1" fromLane="0" toLane="0"/>
</connections>
