"""range_sensor_sim."""
