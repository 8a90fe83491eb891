# A robot joined the arena or was removed from it (a breakdown): the world's JoinEvent or RemovalEvent.
# Published on /vchain/robot_events.
std_msgs/Header header
string robot_id
string event             # join or removal
float64 x                # the start pose of a join, in the world frame (0 for a removal)
float64 y
float64 theta
string reason            # why it was removed ("" for a join)
