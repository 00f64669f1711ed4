<nodes>
  <node id="n0" x="0" y="0"/>
  <node id="n1" x="200" y="0" type="priority"/>
  <node id="n2" x="208" y="0" type="priority"/>
  <node id="n3" x="400" y="0" type="priority"/>
  <node id="n4" x="405" y="0" type="priority"/>
  <node id="n5" x="560" y="40" type="priority"/>
  <node id="n6" x="900" y="40"/>
  <node id="s1" x="200" y="-150"/>
  <node id="s3" x="400" y="150"/>
</nodes>
