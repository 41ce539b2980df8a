-- Low-speed special manoeuvres: reversing and parking.
intent IN ('reversing', 'parking') OR lon_action = 'reverse'
