address: localhost:50051
deadline_s: 0.5
move_deadline_s: 5
connect_timeout_s: 2
