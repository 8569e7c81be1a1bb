Header header
people_msgs/Person[] people
