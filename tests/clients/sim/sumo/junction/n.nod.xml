<nodes>
  <node id="a" x="0" y="0"/>
  <node id="j" x="200" y="0" type="priority"/>
  <node id="b" x="500" y="0"/>
  <node id="n" x="200" y="200"/>
  <node id="s" x="200" y="-200"/>
</nodes>
