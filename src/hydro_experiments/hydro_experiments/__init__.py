"""hydro-servo bring-up and results: offline simulator, launching the graph, recording and replay of rosbag2 bags, experiments, analysis, reports and the hydro command line."""
