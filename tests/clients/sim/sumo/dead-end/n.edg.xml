<edges>
  <edge id="e0" from="n0" to="n1" numLanes="1" speed="20" priority="3"/>
  <edge id="e1" from="n1" to="n2" numLanes="2" speed="20" priority="3"/>
  <edge id="e2" from="n2" to="n3" numLanes="2" speed="20" priority="3"/>
  <edge id="e3" from="n3" to="n4" numLanes="1" speed="20" priority="3"/>
  <edge id="e4" from="n4" to="n5" numLanes="1" speed="20" priority="3"/>
  <edge id="e5" from="n5" to="n6" numLanes="1" speed="20" priority="3"/>
  <edge id="side1" from="s1" to="n1" numLanes="1" speed="14" priority="1"/>
  <edge id="side3" from="s3" to="n3" numLanes="1" speed="14" priority="1"/>
</edges>
