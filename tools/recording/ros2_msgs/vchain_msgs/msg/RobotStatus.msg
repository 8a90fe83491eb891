# A robot's learning state at one of its decisions: its AgentStatus. Published on /<robot>/status.
std_msgs/Header header
string robot_id
string controller        # vc (Q-learning), random or static
bool carrying
int32 target             # the beacon it now approaches, -1 for none
float64[] q_values       # row-major [carrying][action]; actions: source 1, sink 1, source 2, sink 2, ...
float64 cumulative_reward
uint32 avoidances        # of other robots, as it sensed them itself
uint32 decisions
