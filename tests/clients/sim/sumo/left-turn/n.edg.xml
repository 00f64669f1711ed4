<edges>
  <edge id="e1" from="a" to="j" numLanes="3" speed="15"/>
  <edge id="e2" from="j" to="b" numLanes="3" speed="15"/>
</edges>
