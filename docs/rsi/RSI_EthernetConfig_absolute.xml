<!--
  rtctl: robot-side RSI ethernet config, Cartesian corrections, RSI_ON(#ABSOLUTE)

  Copy to the controller next to the RSI context (C:\KRC\ROBOTER\Config\User\Common\SensorInterface\)
  and name it in the ETHERNET object's ConfigFile parameter.  See docs/rsi/README.md.

  Must match the daemon's config (rtctl/runtime/config.py, [rsi]):
    IP_NUMBER  = the sensor PC's address on the robot network  = rsi.listen_host
    PORT       = rsi.listen_port                                (default 49152)
    SENTYPE    = rsi.sentype                                    (default ImFree)
    RKorr      = rsi.cartesian_element, rsi.correction = "cartesian", rsi.mode = "absolute"
  and rsi.robot_address = the KRC4's own address on that network (only its packets are obeyed).
-->
<ROOT>
   <CONFIG>
      <IP_NUMBER>192.168.1.20</IP_NUMBER>  <!-- the sensor PC running rtctl (example address) -->
      <PORT>49152</PORT>
      <SENTYPE>ImFree</SENTYPE>            <!-- comes back as <Sen Type="ImFree"> -->
      <ONLYSEND>FALSE</ONLYSEND>           <!-- FALSE: the robot waits for a reply every cycle -->
   </CONFIG>
   <!-- What the robot sends every IPO cycle.  The order here is the order on the wire; rtctl's
        fast parser expects exactly this order (anything else goes through the full parser). -->
   <SEND>
      <ELEMENTS>
         <ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />   <!-- <RIst X Y Z A B C/> actual -->
         <ELEMENT TAG="DEF_RSol" TYPE="DOUBLE" INDX="INTERNAL" />   <!-- <RSol .../> commanded -->
         <ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL" />  <!-- <AIPos A1..A6/> actual -->
         <ELEMENT TAG="DEF_ASPos" TYPE="DOUBLE" INDX="INTERNAL" />  <!-- <ASPos A1..A6/> commanded -->
         <ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />    <!-- <Delay D=".."/> late count -->
      </ELEMENTS>
   </SEND>
   <!-- What the robot reads from each reply: ETHERNET outputs 1..6 -> POSCORR CorrX..CorrC.
        HOLDON="1": a missed reply repeats the last value.  In #ABSOLUTE mode every value is the
        total offset from the pose at RSI_ON, so repeating it holds the robot where it is;
        HOLDON="0" would command a total of zero - a snap back to the start pose on one miss. -->
   <RECEIVE>
      <ELEMENTS>
         <ELEMENT TAG="RKorr.X" TYPE="DOUBLE" INDX="1" HOLDON="1" />
         <ELEMENT TAG="RKorr.Y" TYPE="DOUBLE" INDX="2" HOLDON="1" />
         <ELEMENT TAG="RKorr.Z" TYPE="DOUBLE" INDX="3" HOLDON="1" />
         <ELEMENT TAG="RKorr.A" TYPE="DOUBLE" INDX="4" HOLDON="1" />
         <ELEMENT TAG="RKorr.B" TYPE="DOUBLE" INDX="5" HOLDON="1" />
         <ELEMENT TAG="RKorr.C" TYPE="DOUBLE" INDX="6" HOLDON="1" />
      </ELEMENTS>
   </RECEIVE>
</ROOT>
