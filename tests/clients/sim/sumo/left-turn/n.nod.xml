<nodes>
  <node id="a" x="0" y="0"/>
  <node id="j" x="200" y="0" type="priority" radius="20"/>
  <node id="b" x="200" y="300"/>
</nodes>
