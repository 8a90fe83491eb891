# The reward of each circuit: the world's ValuesEvent, at the start and whenever an operator changes them.
# Published on /vchain/values.
std_msgs/Header header
float64[] values         # circuit 1 first
