"""A person in front of a camera as skeleton, face and head: MediaPipe's landmarks mapped onto the project's layouts."""
