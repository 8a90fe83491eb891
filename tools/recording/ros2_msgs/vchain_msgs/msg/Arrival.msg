# A robot reached a target: the world's ArrivalEvent. Published on /vchain/arrivals.
std_msgs/Header header   # stamp: the recording's log time (2024-01-01 + simulated time); frame_id: world
string robot_id
int32 target             # the beacon's id
int32 circuit            # 1 is the paper's high-value circuit
bool delivery            # true at a sink (a delivery), false at a source (a pick-up)
float64 reward           # the circuit's value at the arrival
