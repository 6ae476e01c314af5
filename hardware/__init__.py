"""The bench: camera, tracker, function generator, executor and the digital twin."""
