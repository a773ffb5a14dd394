<?xml version="1.0" ?>
<root>
    <agent start_i="3" start_j="4" goal_i="5" goal_j="3"/>
    <agent start_i="0" start_j="6" goal_i="7" goal_j="0"/>
    <agent start_i="4" start_j="1" goal_i="1" goal_j="7"/>
    <agent start_i="4" start_j="5" goal_i="7" goal_j="1"/>
    <agent start_i="1" start_j="6" goal_i="0" goal_j="3"/>
    <agent start_i="2" start_j="4" goal_i="2" goal_j="0"/>
    <agent start_i="4" start_j="7" goal_i="1" goal_j="1"/>
    <agent start_i="2" start_j="7" goal_i="5" goal_j="6"/>
    <agent start_i="7" start_j="6" goal_i="4" goal_j="2"/>
    <agent start_i="3" start_j="3" goal_i="0" goal_j="0"/>
</root>
