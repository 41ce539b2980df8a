-- U-turns.
intent = 'u_turn'
