"""What a run's messages say, as pure functions of decoded protocol messages: h:l states (states), vacancy chains
(chains), avoidances per traversal and the whole analysis (analyze), the pictures (render) and their colours."""
